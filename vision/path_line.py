"""The taped path's centreline, in floor metres, from one camera image.

Method:

1. *Segment.* The floor brightness is estimated by a grey-level closing (dark tape) or
   opening (light tape) wider than the tape, and the image is divided by it: a lighting
   gradient or a vignette cancels, and a fixed ratio threshold separates tape from floor.
   Regions the caller excludes (the robot's silhouette, see :func:`robot_exclusion_px`)
   are masked out.
2. *Topology.* The mask is thinned (Zhang–Suen) at reduced resolution; junction pixels
   (crossing number ≥ 3) split the skeleton into branches, spurs shorter than a few tape
   widths are pruned, and what remains must be simple chains. A junction that survives is a
   branching or self-crossing tape and raises :class:`PathDetectionError`; so does a closed
   loop (the reference path is open).
3. *Measure.* Each chain is mapped to the floor (ray ∩ z = 0) and resampled every few
   millimetres; at every sample the tape's darkness is profiled across the tape *on the
   floor* (floor points projected through the camera model), and the centre is the
   profile's centroid. A symmetric blur or the pixel grid cannot move a centroid, and
   perspective is handled exactly because the profile is laid out in metres. The two ends
   are found the same way along the tape.
4. *Assemble.* Chains are joined end to end, shortest plausible gap first (a gap is where
   the robot's body or a missing piece hides the tape), each gap bridged by a cubic Hermite
   curve matching both tangents; the path starts at the end nearest the robot and is
   resampled every ``step_m`` (5 mm by default).

The result becomes ``control.path.ReferencePath.from_polyline(points_m)`` in the app.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.vision.skeleton import crossing_numbers, order_branches, thin


class PathDetectionError(ValueError):
    """The tape is not one clean open path (none found, branching, crossing, closed, broken)."""


# [grey levels] least step between floor and tape that counts as tape: several times the
# sensor noise of a webcam (2–3 grey levels), so a black or nearly black image has no tape
MIN_TAPE_STEP_GREY = 12.0


@dataclass(frozen=True)
class TapeSpec:
    """What the tape looks like.

    Parameters
    ----------
    width_m
        Tape width [m].
    polarity
        ``"dark"`` (tape darker than the floor) or ``"light"``.
    color_bgr
        If given, segment by closeness to this colour instead of by brightness (for a
        coloured tape on a floor of similar brightness); ``polarity`` is then ignored.
    contrast
        Minimum relative darkness (or lightness, or colour closeness) of a tape pixel, as a
        fraction of the floor's brightness.
    """

    width_m: float = 0.019
    polarity: str = "dark"
    color_bgr: tuple[int, int, int] | None = None
    contrast: float = 0.35

    def __post_init__(self) -> None:
        if not (math.isfinite(self.width_m) and self.width_m > 0.0):
            raise ValueError(f"tape width must be > 0 m, got {self.width_m!r}")
        if self.polarity not in ("dark", "light"):
            raise ValueError(f"tape polarity must be 'dark' or 'light', got {self.polarity!r}")
        if not 0.0 < self.contrast < 1.0:
            raise ValueError(f"tape contrast must be in (0, 1), got {self.contrast!r}")


@dataclass(frozen=True)
class PathSettings:
    """How the centreline is extracted and output.

    ``step_m`` output spacing; ``smooth_m`` Gaussian smoothing along the path; ``max_gap_m``
    the longest hidden stretch bridged; ``min_fragment_m`` shorter isolated pieces are dirt,
    not tape; ``topology_scale`` the image scale the skeleton is computed at (the centre is
    always measured at full resolution).
    """

    step_m: float = 0.005
    smooth_m: float = 0.004
    max_gap_m: float = 0.5
    min_fragment_m: float = 0.04
    max_turn_into_gap_deg: float = 60.0
    topology_scale: float = 0.5

    def __post_init__(self) -> None:
        for name in ("step_m", "max_gap_m", "min_fragment_m", "topology_scale"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class PathLine:
    """The detected centreline.

    ``points_m`` (N, 2) floor metres, ordered from the end nearest the robot, ``step_m``
    apart; ``gaps_m`` arc-length intervals (start, end) bridged without seeing tape;
    ``width_m`` the median measured tape width.
    """

    points_m: np.ndarray
    length_m: float
    gaps_m: tuple[tuple[float, float], ...]
    width_m: float


# ------------------------------------------------------------------------------ segmentation
_BG_SCALE = 4  # the floor-brightness estimate is computed at 1/4 resolution
_END_FIT_WIDTHS = 8.0  # tape widths of centreline the end's parabola is fitted to
_END_TRIM_WIDTHS = 0.75  # the tip's centres lean towards a corner: this much is dropped
_MAP_COLS = 1024  # samples per row of a cv2.remap map
_COARSE_PROFILE_EVERY = 5  # the profile that places the measuring one takes every 5th sample


@dataclass(frozen=True)
class _Planes:
    """Tape-ness as signal / background, kept apart so it is only divided where sampled.

    ``signal`` full-resolution float32 (grey level, or distance to the tape colour);
    ``background`` the same with the tape erased, at 1/_BG_SCALE; ``dark`` whether the
    tape makes the signal smaller than the background.
    """

    signal: np.ndarray
    background: np.ndarray
    dark: bool
    half: np.ndarray | None = None  # signal at exactly half size (INTER_AREA), if made


def _step(signal: np.ndarray, background: np.ndarray, dark: bool) -> np.ndarray:
    """How much darker (lighter) than the floor each pixel is, in grey levels."""
    return background - signal if dark else signal - background


def _strength(signal: np.ndarray, background: np.ndarray, dark: bool) -> np.ndarray:
    # the step, not 1 − signal/background: on a floor too dark to measure (a black image)
    # the ratio is 0/0, which the old form made full-strength tape everywhere
    return np.clip(_step(signal, background, dark) / np.maximum(background, 1.0), 0.0, 1.0)


def _planes(image: np.ndarray, tape: TapeSpec, tape_px: float) -> _Planes:
    if tape.color_bgr is not None:
        img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        diff = img.astype(np.float32) - np.asarray(tape.color_bgr, np.float32)
        # tape pixels are *close* to the tape colour: small signal, like a dark tape
        signal = np.sqrt(np.sum(diff * diff, axis=2))
        dark = True
    else:
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        signal = gray.astype(np.float32)
        dark = tape.polarity == "dark"
    h, w = signal.shape
    if h % _BG_SCALE or w % _BG_SCALE:
        return _Planes(signal, _background(signal, tape_px, erase_dark=dark), dark)
    # area averaging by 2 twice is averaging by 4 (to float rounding), and the half-size
    # image is the one the topology works on: one full-size pass instead of two
    half = cv2.resize(signal, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return _Planes(signal, _background(half, tape_px / 2, erase_dark=dark, scale=2), dark, half)


def tape_strength(image: np.ndarray, tape: TapeSpec, tape_px: float) -> np.ndarray:
    """Per-pixel tape-ness in [0, 1] (0 floor, ~1 full tape contrast), float32.

    The background is the floor brightness with the tape erased by a grey closing (or
    opening) wider than the tape; dividing by it cancels lighting gradients.
    """
    planes = _planes(image, tape, tape_px)
    h, w = planes.signal.shape
    bg = cv2.resize(planes.background, (w, h), interpolation=cv2.INTER_LINEAR)
    return _strength(planes.signal, bg, planes.dark).astype(np.float32)


def _background(g: np.ndarray, tape_px: float, erase_dark: bool, scale: int = 1) -> np.ndarray:
    """Floor level with tape-sized features removed, at 1/_BG_SCALE of full resolution.

    ``g`` is the signal at 1/``scale`` of full resolution, ``tape_px`` in its pixels.
    """
    h, w = g.shape[:2]
    f = _BG_SCALE // scale
    small = cv2.resize(g, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
    k = 2 * math.ceil(0.75 * tape_px * scale / _BG_SCALE) + 3
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    op = cv2.MORPH_CLOSE if erase_dark else cv2.MORPH_OPEN
    small = cv2.morphologyEx(small, op, kernel)
    return cv2.blur(small, (k, k))


def robot_exclusion_px(
    camera: CameraModel,
    centre_xy_m: tuple[float, float],
    radius_m: float,
    height_m: float,
    n: int = 32,
) -> np.ndarray:
    """Image polygon (M, 2) [px] covering a vertical cylinder (the robot's body).

    The convex hull of the projected bottom and top circles: the body and everything on
    it (marker, wheels) is hidden from the tape search.
    """
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.column_stack(
        [centre_xy_m[0] + radius_m * np.cos(a), centre_xy_m[1] + radius_m * np.sin(a)]
    )
    pts = np.vstack(
        [np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.full(n, height_m)])]
    )
    px = camera.project(pts)
    px = px[np.all(np.isfinite(px), axis=1)]
    return cv2.convexHull(px.astype(np.float32)).reshape(-1, 2).astype(np.float64)


# ------------------------------------------------------------------------------ topology
def _skeleton_chains(mask: np.ndarray, scale: float, spur_px: float) -> list[np.ndarray]:
    """Simple chains of the skeleton of ``mask`` (made at ``scale``), in full-scale pixels."""
    # the tape covers a small part of the view: all of the topology runs on the mask's
    # bounding box (plus a margin, so the dilations below are not clipped), which thinning
    # cannot leave, and is the same as on the whole image
    x0, y0, bw, bh = cv2.boundingRect(mask)
    margin = 3
    x0, y0 = max(0, x0 - margin), max(0, y0 - margin)
    x1 = min(mask.shape[1], x0 + bw + 2 * margin)
    y1 = min(mask.shape[0], y0 + bh + 2 * margin)
    chains = _crop_chains(np.ascontiguousarray(mask[y0:y1, x0:x1]), scale, spur_px, (x0, y0))
    return [(pix + (x0, y0) + 0.5) / scale - 0.5 for pix in chains]


def _crop_chains(
    mask: np.ndarray, scale: float, spur_px: float, origin: tuple[int, int]
) -> list[np.ndarray]:
    """Simple chains of the skeleton of ``mask`` (cut out at ``origin``), in its own pixels."""
    skel = thin(mask)
    for _ in range(4):
        cn = crossing_numbers(skel)
        junction = (cn >= 3).astype(np.uint8)
        junction_zone = cv2.dilate(junction, np.ones((3, 3), np.uint8))
        branches = skel & (1 - junction_zone)
        touching = cv2.dilate(junction_zone, np.ones((3, 3), np.uint8))
        chains = []
        spurs = []
        for branch in order_branches(branches):
            if branch.closed:
                raise PathDetectionError("the tape forms a closed loop; the path must be open")
            pix = branch.route_xy
            ends_at_junction = [bool(touching[int(pix[k, 1]), int(pix[k, 0])]) for k in (0, -1)]
            if sum(ends_at_junction) == 1 and len(branch.pixels_xy) < spur_px:
                spurs.append(branch)
            else:
                chains.append((pix, ends_at_junction))
        if cv2.countNonZero(junction) == 0:
            break
        if not spurs:
            y, x = np.argwhere(junction)[0]
            raise PathDetectionError(
                "the tape branches or crosses itself near pixel "
                f"({(x + origin[0]) / scale:.0f}, {(y + origin[1]) / scale:.0f}); "
                "an open path without crossings is needed"
            )
        for spur in spurs:
            skel[spur.pixels_xy[:, 1], spur.pixels_xy[:, 0]] = 0
        # a junction whose spur is gone is a line again: thin once more and re-split
        skel = thin(skel)
    else:
        raise PathDetectionError("the tape's skeleton does not simplify to a path")
    return [pix for pix, _ in chains]


# ------------------------------------------------------------------------------ measurement
def _resample(points: np.ndarray, step: float) -> np.ndarray:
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


class _Sampler:
    """Samples the tape-strength image at floor points (z = 0), NaN where not usable."""

    def __init__(self, camera: CameraModel, planes: _Planes, usable: np.ndarray | None) -> None:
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
        bmx = (mx + 0.5) / _BG_SCALE - 0.5
        bmy = (my + 0.5) / _BG_SCALE - 0.5
        bg = cv2.remap(
            self.planes.background, bmx, bmy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        vals = _strength(sig, bg, self.planes.dark)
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


def _centre_profile(
    sampler: _Sampler, points: np.ndarray, width_m: float, floor_level: float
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
    shift, valid = _centroid(prof, offs, floor_level, width_m)
    prof = np.nan_to_num(prof, nan=0.0)
    peak = prof.max(axis=1)
    width = step * np.sum(prof, axis=1) / np.maximum(peak, 1e-6)
    return points + shift[:, None] * normals, width, valid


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


def _smooth(points: np.ndarray, sigma_samples: float) -> np.ndarray:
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
class _Chain:
    points: np.ndarray  # (n, 2) floor metres, centreline samples
    gaps: tuple[tuple[int, int], ...] = ()  # sample index intervals bridged inside


def _measure_chain(
    sampler: _Sampler, floor: np.ndarray, tape: TapeSpec, settings: PathSettings
) -> tuple[list[np.ndarray], list[float]]:
    """Floor centreline pieces of one skeleton chain, its pixels on the floor (n, 2) [m]
    (split where the tape is not seen)."""
    floor = floor[np.all(np.isfinite(floor), axis=1)]
    if len(floor) < 2:
        return [], []
    pts = _resample(floor, settings.step_m)
    if len(pts) < 3:
        return [], []
    pts = _smooth(pts, 2.0)
    floor_level = 0.15 * tape.contrast
    centres, width, valid = _centre_profile(sampler, pts, tape.width_m, floor_level)
    pts = np.where(valid[:, None], centres, pts)
    widths = list(width[valid])
    pieces = []
    run_start = None
    for i, ok in enumerate([*valid, False]):
        if ok and run_start is None:
            run_start = i
        elif not ok and run_start is not None:
            if i - run_start >= 2:
                pieces.append(pts[run_start:i])
            run_start = None
    return pieces, widths


# ------------------------------------------------------------------------------ assembly
def _hermite(a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray, step: float):
    """Cubic Hermite points strictly between a and b with unit tangents ta, tb."""
    gap = float(np.linalg.norm(b - a))
    n = max(2, math.ceil(gap / step))
    u = np.linspace(0.0, 1.0, n + 1)[1:-1, None]
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * a + h10 * gap * ta + h01 * b + h11 * gap * tb


def _end_tangent(points: np.ndarray, at_start: bool, span_m: float = 0.02) -> np.ndarray:
    """Unit direction pointing *out of* the polyline at one end."""
    p = points if not at_start else points[::-1]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(s, s[-1] - span_m))
    k = min(max(k, 0), len(p) - 2)
    d = p[-1] - p[k]
    return d / max(float(np.linalg.norm(d)), 1e-12)


def _assemble(
    pieces: list[np.ndarray], settings: PathSettings
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Join pieces into one ordered polyline, shortest plausible gap first."""
    cos_max = math.cos(math.radians(settings.max_turn_into_gap_deg))
    paths = [p.copy() for p in pieces]
    gaps: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in paths]
    while len(paths) > 1:
        best = None
        for i in range(len(paths)):
            for j in range(len(paths)):
                if i == j:
                    continue
                for ei in (True, False):  # join path i's end (ei: its start) ...
                    for sj in (True, False):  # ... to path j's start (sj) or end
                        a = paths[i][0] if ei else paths[i][-1]
                        b = paths[j][0] if sj else paths[j][-1]
                        d = b - a
                        dist = float(np.linalg.norm(d))
                        if dist > settings.max_gap_m:
                            continue
                        ta = _end_tangent(paths[i], ei)
                        tb = -_end_tangent(paths[j], sj)  # direction of travel into j
                        if dist > 2 * settings.step_m:
                            u = d / dist
                            if float(ta @ u) < cos_max or float(tb @ u) < cos_max:
                                continue
                        elif float(ta @ tb) < cos_max:
                            continue
                        if best is None or dist < best[0]:
                            best = (dist, i, j, ei, sj)
        if best is None:
            raise PathDetectionError(
                f"the tape is in {len(paths)} pieces that do not join into one path "
                f"(gaps longer than {settings.max_gap_m} m or at a sharp angle)"
            )
        _, i, j, ei, sj = best
        first = paths[i][::-1] if ei else paths[i]  # ends where the gap starts
        second = paths[j] if sj else paths[j][::-1]  # starts where the gap ends
        ta = _end_tangent(first, at_start=False)
        tb = -_end_tangent(second, at_start=True)
        bridge = _hermite(first[-1], ta, second[0], tb, settings.step_m)
        merged = np.vstack([first, bridge, second])
        gap_marks = [(first[-1], second[0]), *gaps[i], *gaps[j]]
        for k in sorted((i, j), reverse=True):
            del paths[k]
            del gaps[k]
        paths.append(merged)
        gaps.append(gap_marks)
    # each gap is a (start, end) pair of arc lengths; tuple() of it cannot tell a type
    # checker that it has two elements, hence the ignore
    return paths[0], [tuple(g) for g in gaps[0]]  # type: ignore[misc]


# ------------------------------------------------------------------------------ entry point
def tape_width_px_max(camera: CameraModel, width_m: float) -> float:
    """The widest the tape can look anywhere in the image [px] (nearest floor point)."""
    w, h = camera.image_size
    grid = np.array([[u, v] for u in np.linspace(0, w - 1, 5) for v in np.linspace(0, h - 1, 5)])
    floor = camera.intersect_plane(grid, 0.0)
    dist = np.linalg.norm(floor - camera.camera_centre_m, axis=1)
    return float(camera.fx * width_m / np.nanmin(dist))


def detect_path(
    image: np.ndarray,
    camera: CameraModel,
    tape: TapeSpec = TapeSpec(),
    settings: PathSettings = PathSettings(),
    start_near_xy_m: tuple[float, float] | None = None,
    exclude_px: list[np.ndarray] | None = None,
) -> PathLine:
    """The tape centreline as an ordered N×2 floor polyline [m].

    Parameters
    ----------
    image
        BGR or grey frame of the camera's size.
    camera
        Calibrated camera (floor frame z = 0 is the tape's plane).
    tape, settings
        What the tape looks like; how the line is extracted.
    start_near_xy_m
        The robot's position: the path starts at the end nearest it (nearest the floor
        origin when not given).
    exclude_px
        Image polygons where the tape is not to be looked for (the robot's silhouette):
        tape hidden there is bridged as a gap.

    Raises
    ------
    PathDetectionError
        No tape, a branching or self-crossing tape, a closed loop, or pieces that cannot
        be joined into one path.
    """
    h, w = image.shape[:2]
    if (w, h) != tuple(camera.image_size):
        raise ValueError(
            f"image is {w}x{h} but the camera model is "
            f"{camera.image_size[0]}x{camera.image_size[1]}"
        )
    tape_px = tape_width_px_max(camera, tape.width_m)
    planes = _planes(image, tape, tape_px)
    usable = np.ones((h, w), dtype=np.uint8)
    for poly in exclude_px or []:
        cv2.fillPoly(usable, [np.round(poly).astype(np.int32).reshape(-1, 1, 2)], 0)
    # the mask only feeds the topology, so it is made at the topology's resolution
    scale = settings.topology_scale
    size_small = (max(1, round(w * scale)), max(1, round(h * scale)))
    halved = planes.half is not None and size_small == planes.half.shape[::-1]
    if halved:
        sig_small = planes.half
        use_small = usable[::2, ::2]  # what INTER_NEAREST picks at exactly half size
    else:
        sig_small = cv2.resize(planes.signal, size_small, interpolation=cv2.INTER_AREA)
        use_small = cv2.resize(usable, size_small, interpolation=cv2.INTER_NEAREST)
    bg_small = cv2.resize(planes.background, size_small, interpolation=cv2.INTER_LINEAR)
    strength_small = _strength(sig_small, bg_small, planes.dark)
    # relative contrast alone sees tape in sensor noise on a very dark floor: a tape pixel
    # must also stand out by a few noise levels in absolute terms
    visible = _step(sig_small, bg_small, planes.dark) >= MIN_TAPE_STEP_GREY
    mask = ((strength_small >= tape.contrast) & visible & (use_small > 0)).astype(np.uint8)
    if cv2.countNonZero(mask) == 0:
        raise PathDetectionError("no tape found in the image")
    spur_px = max(6.0, 3.0 * tape_px * scale)
    chains_px = _skeleton_chains(mask, scale, spur_px)
    sampler = _Sampler(camera, planes, usable if exclude_px else None)
    pieces: list[np.ndarray] = []
    widths: list[float] = []
    # one pixel-to-floor solve for all chains: its Newton iteration costs per call, and
    # each point's result does not depend on the others in the batch
    floor_all = camera.intersect_plane(np.vstack(chains_px), 0.0)[:, :2]
    splits = np.cumsum([len(pix) for pix in chains_px])[:-1]
    for floor in np.split(floor_all, splits):
        got, wds = _measure_chain(sampler, floor, tape, settings)
        pieces.extend(got)
        widths.extend(wds)
    lengths = [float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) for p in pieces]
    pieces = [p for p, ln in zip(pieces, lengths, strict=True) if ln >= settings.min_fragment_m]
    if not pieces:
        raise PathDetectionError("no piece of tape long enough to be a path")
    width_m = float(np.median(widths)) if widths else tape.width_m
    level = _tape_level(sampler, pieces)
    pieces = [_smooth(p, settings.smooth_m / settings.step_m) for p in pieces]
    path, gap_ends = _assemble(pieces, settings)
    for at_start in (True, False):
        path = _fit_end(path, at_start, sampler, tape.width_m, level)
    if start_near_xy_m is not None:
        ref = np.asarray(start_near_xy_m, dtype=np.float64)
    else:
        ref = np.zeros(2)
    if np.linalg.norm(path[-1] - ref) < np.linalg.norm(path[0] - ref):
        path = path[::-1]
    out = _resample(path, settings.step_m)
    length = float(np.sum(np.linalg.norm(np.diff(out, axis=0), axis=1)))
    out.setflags(write=False)
    return PathLine(out, length, _gap_intervals(out, gap_ends), width_m)


def _fit_end(
    path: np.ndarray, at_start: bool, sampler: _Sampler, width_m: float, level: float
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
    trimmed = _cut_back(p, _END_TRIM_WIDTHS * width_m)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(trimmed, axis=0), axis=1))])
    q = trimmed[s >= s[-1] - _END_FIT_WIDTHS * width_m]
    if len(q) < 4:
        return path
    origin = q[-1]
    ex = (q[-1] - q[0]) / max(float(np.linalg.norm(q[-1] - q[0])), 1e-12)
    ey = np.array([-ex[1], ex[0]])
    qa, qb, qc = np.polyfit((q - origin) @ ex, (q - origin) @ ey, 2)

    def curve(x: np.ndarray) -> np.ndarray:
        return origin + x[:, None] * ex + (qa * x**2 + qb * x + qc)[:, None] * ey

    step = min(1e-3, width_m / 20.0)
    xs = np.arange(-width_m, 2.0 * width_m + 1e-12, step)
    tangent = ex + (2.0 * qa * xs + qb)[:, None] * ey
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = tangent @ np.array([[0.0, 1.0], [-1.0, 0.0]])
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


def _cut_back(p: np.ndarray, cut_m: float) -> np.ndarray:
    """The polyline ``p`` shortened by ``cut_m`` of arc length at its last end."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    keep_m = s[-1] - cut_m
    if keep_m <= 0.0:
        return p[:1]
    k = int(np.searchsorted(s, keep_m))  # s[k-1] < keep_m <= s[k]
    a = (keep_m - s[k - 1]) / max(s[k] - s[k - 1], 1e-12)
    return np.vstack([p[:k], p[k - 1] + a * (p[k] - p[k - 1])])


def _tape_level(sampler: _Sampler, pieces: list[np.ndarray]) -> float:
    """Typical tape strength on the centreline (the 'full' level of the end profile)."""
    vals = np.concatenate([sampler(p) for p in pieces])
    vals = vals[np.isfinite(vals)]
    return float(np.median(vals)) if len(vals) else 1.0


def _gap_intervals(
    path: np.ndarray, gap_ends: list[tuple[np.ndarray, np.ndarray]]
) -> tuple[tuple[float, float], ...]:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    out = []
    for a, b in gap_ends:
        sa = float(s[int(np.argmin(np.linalg.norm(path - a, axis=1)))])
        sb = float(s[int(np.argmin(np.linalg.norm(path - b, axis=1)))])
        out.append((min(sa, sb), max(sa, sb)))
    return tuple(sorted(out))
