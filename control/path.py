"""Reference paths parametrised by arc length.

A path is stored as dense samples (s, x, y, heading, curvature) and interpolated linearly.
Built from lines and arcs the samples are exact (1 mm apart: the chord error on a 0.27 m arc
is below 1 µm); built from a measured polyline (vision) heading and curvature are estimated
from the smoothed points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _smooth_open(values: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of an open curve's coordinate (uniform samples) without bending
    its ends.

    Padding by repeating or mirroring the end values flattens the curve there and tilts the
    estimated heading at both ends. Here each end is continued by the quadratic that fits
    its last 3σ of samples: a straight end continues straight, an arc as an arc.
    """
    from scipy.ndimage import gaussian_filter1d

    n = len(values)
    n_pad = math.ceil(4.0 * sigma) + 1
    m = min(n, max(3, math.ceil(3.0 * sigma)))
    k = np.arange(m, dtype=float)
    head_fit = np.polyfit(k, values[:m], min(2, m - 1))
    tail_fit = np.polyfit(k, values[n - m :], min(2, m - 1))
    head = np.polyval(head_fit, np.arange(-n_pad, 0, dtype=float))
    tail = np.polyval(tail_fit, np.arange(m, m + n_pad, dtype=float))
    padded = np.concatenate([head, values, tail])
    return gaussian_filter1d(padded, sigma, mode="nearest")[n_pad : n_pad + n]


class PathError(ValueError):
    """A path that cannot be tracked (too short, repeated points, bad segment)."""


@dataclass(frozen=True)
class Line:
    """A straight segment of ``length_m``."""

    length_m: float


@dataclass(frozen=True)
class Arc:
    """A circular arc of ``radius_m``, turning ``angle_rad`` (positive: left, CCW)."""

    radius_m: float
    angle_rad: float


@dataclass(frozen=True)
class PathPoint:
    """Geometry of the path at one arc length."""

    s_m: float
    x_m: float
    y_m: float
    heading_rad: float
    curvature_1pm: float


class ReferencePath:
    """An open planar path with arc-length parameter s ∈ [0, length]."""

    def __init__(
        self,
        s_m: np.ndarray,
        xy_m: np.ndarray,
        heading_rad: np.ndarray,
        curvature_1pm: np.ndarray,
    ) -> None:
        if len(s_m) < 2 or not np.all(np.diff(s_m) > 0):
            raise PathError("a path needs at least two distinct points in order")
        self._s = np.asarray(s_m, dtype=float)
        self._xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        self._heading = np.unwrap(np.asarray(heading_rad, dtype=float))
        self._kappa = np.asarray(curvature_1pm, dtype=float)
        # cached segment directions for closest-point queries
        self._seg = np.diff(self._xy, axis=0)
        self._seg_len2 = np.einsum("ij,ij->i", self._seg, self._seg)
        self._from_segments = False

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_segments(
        cls,
        start_xy_m: tuple[float, float],
        start_heading_rad: float,
        segments: list[Line | Arc],
        step_m: float = 1e-3,
    ) -> ReferencePath:
        """Lines and arcs joined tangentially, starting at a point and heading."""
        if not segments:
            raise PathError("a path needs at least one segment")
        x, y, th = float(start_xy_m[0]), float(start_xy_m[1]), float(start_heading_rad)
        s0 = 0.0
        s_all, xy_all, th_all, k_all = [np.array([0.0])], [np.array([[x, y]])], [np.array([th])], []
        first_kappa = None
        for seg in segments:
            if isinstance(seg, Line):
                if not seg.length_m > 0:
                    raise PathError(f"line length must be > 0, got {seg.length_m}")
                length, kappa = seg.length_m, 0.0
            elif isinstance(seg, Arc):
                if not (seg.radius_m > 0 and seg.angle_rad != 0):
                    raise PathError(f"arc needs radius > 0 and a non-zero angle, got {seg}")
                length = seg.radius_m * abs(seg.angle_rad)
                kappa = math.copysign(1.0 / seg.radius_m, seg.angle_rad)
            else:
                raise PathError(f"unknown segment {seg!r}")
            if first_kappa is None:
                first_kappa = kappa
            n = max(2, math.ceil(length / step_m))
            u = np.linspace(0.0, length, n + 1)[1:]
            if kappa == 0.0:
                xs, ys, ths = x + u * math.cos(th), y + u * math.sin(th), np.full_like(u, th)
            else:
                ths = th + kappa * u
                xs = x + (np.sin(ths) - math.sin(th)) / kappa
                ys = y - (np.cos(ths) - math.cos(th)) / kappa
            s_all.append(s0 + u)
            xy_all.append(np.column_stack([xs, ys]))
            th_all.append(ths)
            k_all.append(np.full_like(u, kappa))
            x, y, th, s0 = float(xs[-1]), float(ys[-1]), float(ths[-1]), s0 + length
        # the curvature of a sample is that of the segment it ends; the start takes the first
        kappas = np.concatenate([[first_kappa], *k_all])
        path = cls(np.concatenate(s_all), np.vstack(xy_all), np.concatenate(th_all), kappas)
        path._from_segments = True
        return path

    @classmethod
    def from_polyline(cls, xy_m: np.ndarray, smooth_m: float = 0.02) -> ReferencePath:
        """A measured centreline (N×2, ordered from start to end).

        Heading and curvature are estimated from the points after a Gaussian smoothing of
        width ``smooth_m`` along the arc length (curvature from a raw polyline is noise).
        """
        pts = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
        pts = pts[keep]
        if len(pts) < 3:
            raise PathError(f"a measured path needs at least 3 distinct points, got {len(pts)}")
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        ds = s[-1] / (len(s) - 1)
        sigma = max(smooth_m / ds, 1e-6)
        xs, ys = _smooth_open(pts[:, 0], sigma), _smooth_open(pts[:, 1], sigma)
        dx, dy = np.gradient(xs, s), np.gradient(ys, s)
        ddx, ddy = np.gradient(dx, s), np.gradient(dy, s)
        heading = np.arctan2(dy, dx)
        kappa = (dx * ddy - dy * ddx) / np.maximum((dx * dx + dy * dy) ** 1.5, 1e-12)
        return cls(s, pts, heading, kappa)

    # --- queries -------------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return float(self._s[-1])

    @property
    def arc_lengths_m(self) -> np.ndarray:
        """The samples' arc lengths s, (N,) (a copy)."""
        return self._s.copy()

    @property
    def curvatures_1pm(self) -> np.ndarray:
        """The samples' curvature κ, (N,) (a copy; :meth:`at` uses entry i+1 between samples
        i and i+1)."""
        return self._kappa.copy()

    @property
    def points_m(self) -> np.ndarray:
        """The path samples, N×2 (a copy)."""
        return self._xy.copy()

    def at(self, s_m: float) -> PathPoint:
        """Geometry at arc length s (clamped to the path)."""
        s = min(max(s_m, 0.0), self.length_m)
        i = int(np.searchsorted(self._s, s, side="right")) - 1
        i = min(max(i, 0), len(self._s) - 2)
        s0, s1 = self._s[i], self._s[i + 1]
        a = (s - s0) / (s1 - s0)
        x = self._xy[i, 0] + a * (self._xy[i + 1, 0] - self._xy[i, 0])
        y = self._xy[i, 1] + a * (self._xy[i + 1, 1] - self._xy[i, 1])
        th = self._heading[i] + a * (self._heading[i + 1] - self._heading[i])
        # curvature is piecewise constant between samples: take the segment's end value
        return PathPoint(s, float(x), float(y), float(th), float(self._kappa[i + 1]))

    def distance_to(self, x_m: float | np.ndarray, y_m: float | np.ndarray) -> np.ndarray:
        """Unsigned distance from point(s) to the path polyline [m]."""
        q = np.column_stack([np.atleast_1d(x_m), np.atleast_1d(y_m)]).astype(float)
        out = np.empty(len(q))
        for k, p in enumerate(q):
            rel = p - self._xy[:-1]
            t = np.clip(np.einsum("ij,ij->i", rel, self._seg) / self._seg_len2, 0.0, 1.0)
            d = rel - t[:, None] * self._seg
            out[k] = math.sqrt(float(np.min(np.einsum("ij,ij->i", d, d))))
        return out

    def closest_s(self, x_m: float, y_m: float, s_lo_m: float, s_hi_m: float) -> float:
        """Arc length of the path point closest to (x, y) among s ∈ [s_lo, s_hi] (a window,
        so that a path passing near itself is not mistaken for its other part)."""
        lo = max(0, int(np.searchsorted(self._s, s_lo_m, side="right")) - 1)
        hi = min(len(self._s) - 1, int(np.searchsorted(self._s, s_hi_m, side="left")) + 1)
        if hi <= lo:
            lo, hi = max(0, hi - 1), min(len(self._s) - 1, lo + 1)
        xy, seg, seg2 = self._xy[lo:hi], self._seg[lo:hi], self._seg_len2[lo:hi]
        rel = np.array([x_m, y_m]) - xy
        t = np.clip(np.einsum("ij,ij->i", rel, seg) / seg2, 0.0, 1.0)
        d = rel - t[:, None] * seg
        k = int(np.argmin(np.einsum("ij,ij->i", d, d)))
        return float(self._s[lo + k] + t[k] * (self._s[lo + k + 1] - self._s[lo + k]))

    def curvature_changes_m(self, tol_1pm: float = 1e-6) -> np.ndarray:
        """Arc lengths where the curvature jumps (joints of lines and arcs), ascending.

        Empty for a measured path: its smoothed curvature changes everywhere and jumps
        nowhere.
        """
        if not self._from_segments:
            return np.empty(0)
        jumps = np.nonzero(np.abs(np.diff(self._kappa)) > tol_1pm)[0]
        return self._s[jumps]
