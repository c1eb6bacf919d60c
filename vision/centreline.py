"""Stage 3 of path detection: the tape's centre measured on the floor.

Each chain is mapped to the floor (ray ∩ z = 0) and resampled every few millimetres; at
every sample the tape's darkness is profiled across the tape *on the floor* (floor points
projected through the camera model), and the centre is the profile's centroid. A symmetric
blur or the pixel grid cannot move a centroid, and perspective is handled exactly because
the profile is laid out in metres. The two ends are found the same way along the tape.

In: chains on the floor and the :class:`~wmrtrack.vision.tape_mask.Planes`. Out: measured
centreline pieces (floor metres) and their widths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.vision.path_types import PathSettings
from wmrtrack.vision.tape_mask import BG_SCALE, Planes, TapeSpec, strength

_END_FIT_WIDTHS = 8.0  # tape widths of centreline the end's parabola is fitted to


_END_TRIM_WIDTHS = 0.75  # the tip's centres lean towards a corner: this much is dropped


_MAP_COLS = 1024  # samples per row of a cv2.remap map


_COARSE_PROFILE_EVERY = 5  # the profile that places the measuring one takes every 5th sample


def resample(points: np.ndarray, step: float) -> np.ndarray:
    """A polyline resampled at uniform arc-length spacing (ends kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0.0:
        return points[:1]
    n = max(2, round(s[-1] / step) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])])


def _tangents(points: np.ndarray) -> np.ndarray:
    d = np.gradient(points, axis=0)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)


def _maps(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Zeroed float32 x and y maps for cv2.remap with room for ``n`` samples.

    cv2.remap takes maps of fewer than 32767 rows and columns, and a long path's profiles
    hold 10⁴–10⁵ samples: they are laid out in rows of _MAP_COLS, the last one padded.
    """
    rows = max(1, -(-n // _MAP_COLS))
    return np.zeros((rows, _MAP_COLS), np.float32), np.zeros((rows, _MAP_COLS), np.float32)


class Sampler:
    """Samples the tape-strength image at floor points (z = 0), NaN where not usable."""

    def __init__(self, camera: CameraModel, planes: Planes, usable: np.ndarray | None) -> None:
        """``usable`` 0 where the tape is not to be looked for; None: usable everywhere."""
        self.camera = camera
        self.planes = planes
        self.usable = usable

    def __call__(self, floor_xy: np.ndarray) -> np.ndarray:
        """Values at floor points (..., 2)."""
        shape = floor_xy.shape[:-1]
        flat = floor_xy.reshape(-1, 2)
        px = self.camera.project(np.column_stack([flat, np.zeros(len(flat))]))
        finite = np.all(np.isfinite(px), axis=1)
        mx, my = _maps(len(px))
        mx.reshape(-1)[: len(px)] = np.where(finite, px[:, 0], 0.0)
        my.reshape(-1)[: len(px)] = np.where(finite, px[:, 1], 0.0)
        return self._at_maps(mx, my, finite).reshape(shape)

    def profiles(self, centres: np.ndarray, dirs: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Values at centres[i] + offsets[j]·dirs[i], (n, k).

        Only the two ends and the middle of each profile go through the camera model; the
        pixels between follow the quadratic through those three. Over a few centimetres
        perspective and distortion bend a line by far less than 0.01 px, and this is ~20×
        cheaper than projecting every sample. The samples' pixels are laid out directly in
        float32, the precision cv2.remap reads them in.
        """
        a = float(np.max(np.abs(offsets)))
        n, k = len(centres), len(offsets)
        three = np.concatenate([centres - a * dirs, centres, centres + a * dirs])
        px = self.camera.project(np.column_stack([three, np.zeros(3 * n)]))
        finite = np.all(np.isfinite(px.reshape(3, n, 2)), axis=(0, 2))
        px[~np.tile(finite, 3)] = 0.0
        lo, mid, hi = px[:n], px[n : 2 * n], px[2 * n :]
        # quadratic through (−1, lo), (0, mid), (1, hi)
        c1 = (0.5 * (hi - lo)).astype(np.float32)
        c2 = (0.5 * (hi + lo) - mid).astype(np.float32)
        mid = mid.astype(np.float32)
        u = (offsets / a).astype(np.float32)  # in [-1, 1]
        u2 = u * u
        mx, my = _maps(n * k)
        for axis, m in ((0, mx), (1, my)):
            grid = m.reshape(-1)[: n * k].reshape(n, k)
            np.multiply(u[None, :], c1[:, axis, None], out=grid)
            grid += u2[None, :] * c2[:, axis, None]
            grid += mid[:, axis, None]
        return self._at_maps(mx, my, np.repeat(finite, k)).reshape(n, k)

    def _at_maps(self, mx: np.ndarray, my: np.ndarray, finite: np.ndarray) -> np.ndarray:
        """Values at the pixels of maps from :func:`_maps` (the first len(finite) count)."""
        n = len(finite)
        h, w = self.planes.signal.shape
        x, y = mx.reshape(-1)[:n], my.reshape(-1)[:n]
        ok = finite & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
        sig = cv2.remap(
            self.planes.signal, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        # background pixel centres sit at (i + 0.5)·scale − 0.5 in full-resolution pixels
        bmx = (mx + 0.5) / BG_SCALE - 0.5
        bmy = (my + 0.5) / BG_SCALE - 0.5
        bg = cv2.remap(
            self.planes.background, bmx, bmy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        vals = strength(sig, bg, self.planes.dark)
        out = vals.reshape(-1)[:n].astype(np.float64)
        if self.usable is not None:
            use = cv2.remap(
                self.usable,
                mx,
                my,
                cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            ok &= use.reshape(-1)[:n] != 0
        out[~ok] = np.nan
        return out


def centre_profile(
    sampler: Sampler, points: np.ndarray, width_m: float, floor_level: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Recentre each point on the tape: (centres (n,2), widths (n,), valid (n,)).

    The centre is the centroid of the tape's darkness profiled across the tape, ±1.5 tape
    widths. Measured from the skeleton alone it is ~0.05 mm worse on average: the
    skeleton's direction, from pixels of the reduced image, is off by degrees and the
    profile must run square to the tape. So a profile five times coarser first moves the
    points onto the tape, and the full profile is taken there, square to the direction of
    the moved points (a second full-density profile gave the same, at 1.7× the cost).
    """
    step = min(1e-3, width_m / 20.0)
    half = 1.5 * width_m
    offs = np.arange(-half, half + 1e-12, step)
    coarse = offs[::_COARSE_PROFILE_EVERY]
    normals = _normals(points)
    shift, valid = _centroid(
        sampler.profiles(points, normals, coarse), coarse, floor_level, width_m
    )
    points = points + shift[:, None] * normals
    normals = _normals(points)
    prof = sampler.profiles(points, normals, offs)
    shift, valid = _centroid(_on_own_floor(prof, offs, width_m), offs, floor_level, width_m)
    prof = np.nan_to_num(prof, nan=0.0)
    peak = prof.max(axis=1)
    width = step * np.sum(prof, axis=1) / np.maximum(peak, 1e-6)
    return points + shift[:, None] * normals, width, valid


_WINDOW_WIDTHS = 0.8  # the final centroid looks this far either side: the tape and its blur


def _on_own_floor(prof: np.ndarray, offs: np.ndarray, width_m: float) -> np.ndarray:
    """Profiles with their own floor taken off and cut to the tape and its blurred edges.

    On a textured floor (wood grain, a seam beside the tape, carpet) the floor is not zero
    strength and not the same on both sides: a centroid over ±1.5 widths leans towards the
    darker side by a millimetre. Each profile's floor is the line through the medians of
    its two outer stretches; what remains beyond ±0.8 widths is dropped.
    """
    left = offs < -1.1 * width_m
    right = offs > 1.1 * width_m
    # a profile with a NaN sample is not valid anyway (_centroid): plain medians, which
    # carry its NaN there, at a fraction of nanmedian's cost
    f_left = np.median(prof[:, left], axis=1)
    f_right = np.median(prof[:, right], axis=1)
    u = (offs - offs[0]) / (offs[-1] - offs[0])
    floor = f_left[:, None] * (1.0 - u) + f_right[:, None] * u
    out = prof - np.clip(floor, 0.0, None)
    out[:, np.abs(offs) > _WINDOW_WIDTHS * width_m] = 0.0
    return out


def _normals(points: np.ndarray) -> np.ndarray:
    """Unit normals (n, 2) of a polyline: its tangents rotated +90°."""
    return _tangents(points) @ np.array([[0.0, 1.0], [-1.0, 0.0]])


def _centroid(
    prof: np.ndarray, offs: np.ndarray, floor_level: float, width_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centroid offsets (n,) of profiles (n, k) sampled at ``offs`` (0 where not valid)."""
    valid = np.all(np.isfinite(prof), axis=1)
    # noise on the floor on both sides would pull the centroid nowhere on average, but a
    # floor threshold keeps far-off specks from adding variance
    weight = np.clip(np.nan_to_num(prof, nan=0.0) - floor_level, 0.0, None)
    mass = weight.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = (weight * offs).sum(axis=1) / mass
    valid &= (mass > 0) & np.isfinite(shift) & (np.abs(shift) < 0.6 * width_m)
    return np.where(valid, shift, 0.0), valid


def smooth(points: np.ndarray, sigma_samples: float) -> np.ndarray:
    if sigma_samples <= 0.0 or len(points) < 5:
        return points
    out = points.copy()
    # smooth the interior only: a Gaussian with 'nearest' padding pulls curved ends inward
    out[:, 0] = gaussian_filter1d(points[:, 0], sigma_samples, mode="nearest")
    out[:, 1] = gaussian_filter1d(points[:, 1], sigma_samples, mode="nearest")
    k = math.ceil(2 * sigma_samples)
    out[:k] = points[:k]
    out[-k:] = points[-k:]
    return out


@dataclass(frozen=True)
class Piece:
    """A measured stretch of centreline: points (n, 2) [m] every ``step_m``, and the median
    tape width measured across it [m]."""

    points: np.ndarray
    width_m: float


_JUNCTION_TRIM_WIDTHS = 1.5  # a profile this near a junction also sees the other strand


def measure_chain(
    sampler: Sampler,
    floor: np.ndarray,
    tape: TapeSpec,
    settings: PathSettings,
    at_junction: tuple[bool, bool] = (False, False),
) -> list[Piece]:
    """Floor centreline pieces of one skeleton chain, its pixels on the floor (n, 2) [m]
    (split where the tape is not seen).

    An end that met a junction is cut back by 1.5 tape widths first: the profiles there
    also cross the other strand and pull the centre towards it; the assembly bridges the
    crossing instead.
    """
    floor = floor[np.all(np.isfinite(floor), axis=1)]
    if len(floor) < 2:
        return []
    trim = _JUNCTION_TRIM_WIDTHS * tape.width_m
    if at_junction[1]:
        floor = cut_back(floor, trim)
    if at_junction[0]:
        floor = cut_back(floor[::-1], trim)[::-1]
    if len(floor) < 2:
        return []
    pts = resample(floor, settings.step_m)
    if len(pts) < 3:
        return []
    pts = smooth(pts, 2.0)
    floor_level = 0.15 * tape.contrast
    centres, width, valid = centre_profile(sampler, pts, tape.width_m, floor_level)
    pts = np.where(valid[:, None], centres, pts)
    pieces = []
    run_start = None
    for i, ok in enumerate([*valid, False]):
        if ok and run_start is None:
            run_start = i
        elif not ok and run_start is not None:
            if i - run_start >= 2:
                pieces.append(Piece(pts[run_start:i], float(np.median(width[run_start:i]))))
            run_start = None
    return pieces


def _end_frame(p: np.ndarray, width_m: float):
    """A quadratic fitted to the last few tape widths of ``p`` (its end last), in a frame at
    the end: (curve(x) → points, tangent(x) → unit vectors, the frame's origin, its x axis),
    x [m] along the end's direction. None when the stretch is too short to fit."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    q = p[s >= s[-1] - _END_FIT_WIDTHS * width_m]
    if len(q) < 4:
        return None
    origin = q[-1]
    ex = (q[-1] - q[0]) / max(float(np.linalg.norm(q[-1] - q[0])), 1e-12)
    ey = np.array([-ex[1], ex[0]])
    qa, qb, qc = np.polyfit((q - origin) @ ex, (q - origin) @ ey, 2)

    def curve(x: np.ndarray) -> np.ndarray:
        return origin + x[:, None] * ex + (qa * x**2 + qb * x + qc)[:, None] * ey

    def tangent(x: np.ndarray) -> np.ndarray:
        t = ex + (2.0 * qa * x + qb)[:, None] * ey
        return t / np.linalg.norm(t, axis=1, keepdims=True)

    return curve, tangent, origin, ex


def extend_into_hidden(
    points: np.ndarray,
    at_start: bool,
    sampler: Sampler,
    width_m: float,
    level: float,
    step_m: float,
    max_m: float,
) -> np.ndarray:
    """``points`` extended at one end into a region the tape search left out (the robot's
    silhouette, a generous cylinder), as far as the tape is still seen clean there.

    The exclusion keeps the robot's dark body from joining the tape's skeleton; it hides a
    few centimetres of tape in front of and behind the body too, which a bridge would then
    only guess. ``sampler`` looks everywhere; each step ahead along the end's parabola is
    profiled across, and accepted while the profile is the tape's alone: floor on both
    sides, tape in the middle, its centre near the parabola. The body's edge, its shadow
    or the image border end it.
    """
    p = points[::-1] if at_start else points
    frame = _end_frame(p, width_m)
    if frame is None:
        return points
    curve, tangent, _, _ = frame
    xs = np.arange(step_m, max_m + 1e-12, step_m)
    centres = curve(xs)
    normals = tangent(xs) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    res = min(1e-3, width_m / 20.0)
    offs = np.arange(-1.5 * width_m, 1.5 * width_m + 1e-12, res)
    shifts, n = [], 0
    # a chunk of steps at a time: the body usually ends it within a few centimetres, and
    # profiling all max_m of it would cost most of the extension's time
    for k in range(0, len(xs), _HIDDEN_CHUNK):
        sl = slice(k, k + _HIDDEN_CHUNK)
        shift, clean = _clean_profiles(
            sampler.profiles(centres[sl], normals[sl], offs) / max(level, 1e-6), offs, width_m
        )
        shifts.append(shift)
        good = int(np.argmin(clean)) if not clean.all() else len(clean)
        n += good
        if good < len(clean):
            break
    shift = np.concatenate(shifts)
    # the last width before the body leans towards it (its edge blurs into the profile's
    # side before the side fails the test): dropped, the bridge starts on clean centres
    n -= math.ceil(width_m / step_m)
    if n <= 0:
        return points
    ext = centres[:n] + shift[:n, None] * normals[:n]
    out = np.vstack([p, ext])
    return out[::-1] if at_start else out


_HIDDEN_CHUNK = 8  # steps profiled at once when following the tape into the exclusion


def _clean_profiles(
    prof: np.ndarray, offs: np.ndarray, width_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(centroid shift, clean) of profiles (n, k) in units of the tape's level: clean when
    the profile is the tape's alone — floor on both sides, tape in the middle, its centre
    near where it was looked for."""
    left, right = offs < -1.1 * width_m, offs > 1.1 * width_m
    core = np.abs(offs) < 0.3 * width_m
    weight = np.clip(np.nan_to_num(prof, nan=0.0) - 0.15, 0.0, None)
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = (weight * offs).sum(axis=1) / weight.sum(axis=1)
    clean = (
        np.all(np.isfinite(prof), axis=1)
        # floor on both sides: the body's dark side (or the tape running on under it)
        # makes a side as strong as the tape; grain and seams stay well below half
        & (prof[:, left].mean(axis=1) < 0.5)
        & (prof[:, right].mean(axis=1) < 0.5)
        & (prof[:, core].mean(axis=1) > 0.6)
        & (np.abs(shift) < 0.25 * width_m)
    )
    return shift, clean


def fit_end(
    path: np.ndarray, at_start: bool, sampler: Sampler, width_m: float, level: float
) -> np.ndarray:
    """Move one end of the centreline to where the tape physically ends.

    Thinning stops about half a width short of a square end and its last pixels fork
    towards the end's corners, so the centres measured within a width of the tip lean
    sideways: that stretch is dropped, a parabola is fitted to the next few widths of
    centreline (a straight tangent from one noisy point swings the end by millimetres, and
    the tape may still be curving), and the tape's strength is profiled along the parabola
    past the end. The end is where the strength first falls to half its level coming from
    inside: a symmetric blur leaves the half-level point of an edge where it is, whereas an
    area rule also counts darker floor texture just past the end. Where no end can be
    measured (the tape runs out of view or under the robot) the path is left as it is.
    """
    p = path[::-1] if at_start else path  # the end in question last
    trimmed = cut_back(p, _END_TRIM_WIDTHS * width_m)
    frame = _end_frame(trimmed, width_m)
    if frame is None:
        return path
    curve, tangent, origin, ex = frame
    step = min(1e-3, width_m / 20.0)
    xs = np.arange(-width_m, 2.0 * width_m + 1e-12, step)
    normal = tangent(xs) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    across = np.linspace(-0.2 * width_m, 0.2 * width_m, 5)
    prof = sampler(curve(xs)[:, None, :] + across[None, :, None] * normal[:, None, :])
    if not np.all(np.isfinite(prof)):
        return path
    strength = prof.mean(axis=1) / max(level, 1e-6)
    below = np.nonzero(strength < 0.5)[0]
    if len(below) == 0 or below[0] == 0:
        return path  # no edge in the window: nothing trustworthy to move the end to
    k = int(below[0])
    frac = (strength[k - 1] - 0.5) / max(strength[k - 1] - strength[k], 1e-9)
    x_end = float(xs[k - 1] + frac * step)
    x_kept = (trimmed - origin) @ ex
    if x_end > 0.0:
        extra = np.append(np.arange(step, x_end, 2e-3), x_end)
        out = np.vstack([trimmed, curve(extra)])
    else:
        out = np.vstack([trimmed[x_kept < x_end], curve(np.array([x_end]))])
    return out[::-1] if at_start else out


def cut_back(p: np.ndarray, cut_m: float) -> np.ndarray:
    """The polyline ``p`` shortened by ``cut_m`` of arc length at its last end."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    keep_m = s[-1] - cut_m
    if keep_m <= 0.0:
        return p[:1]
    k = int(np.searchsorted(s, keep_m))  # s[k-1] < keep_m <= s[k]
    a = (keep_m - s[k - 1]) / max(s[k] - s[k - 1], 1e-12)
    return np.vstack([p[:k], p[k - 1] + a * (p[k] - p[k - 1])])


def tape_level(sampler: Sampler, pieces: list[np.ndarray]) -> float:
    """Typical tape strength on the centreline (the 'full' level of the end profile)."""
    vals = np.concatenate([sampler(p) for p in pieces])
    vals = vals[np.isfinite(vals)]
    return float(np.median(vals)) if len(vals) else 1.0
