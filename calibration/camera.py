"""Pinhole camera with OpenCV lens distortion, fixed above the floor.

The model is OpenCV's (``cv2.projectPoints``): a point X_floor [m] in the floor frame goes
to the camera frame as X_cam = R(rvec)·X_floor + tvec, to normalised coordinates
(x, y) = (X_c/Z_c, Y_c/Z_c), through the distortion

.. math::
    x_d = x\\,\\frac{1 + k_1 r^2 + k_2 r^4 + k_3 r^6}{1 + k_4 r^2 + k_5 r^4 + k_6 r^6}
          + 2 p_1 x y + p_2 (r^2 + 2 x^2)

(and symmetrically for y_d), then through K to pixels. The floor frame has z up, so a
camera above the floor has a positive ``camera_centre_m[2]``.

Pixels are inverted back to rays by Newton's method on the distortion itself (the
default iteration count of ``cv2.undistortPoints`` leaves pixels of error under strong
distortion), so pixel → plane → pixel round-trips to well under 1e-6 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

# distortion vector lengths OpenCV accepts that this model handles (no thin prism / tilt)
_SUPPORTED_DIST_LENGTHS = (4, 5, 8)
_NEWTON_MAX_ITER = 60
_NEWTON_TOL = 1e-26  # squared residual [normalised units²]: 1e-13, ~1e-10 px at f = 1000 px


class CameraModelError(ValueError):
    """A camera model built from inconsistent or non-finite numbers."""


def _as_float_array(value: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if len(shape) == 1:
        arr = arr.reshape(-1)
    if arr.shape != shape:
        raise CameraModelError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CameraModelError(f"{name} contains non-finite values")
    arr.setflags(write=False)
    return arr


def _distort(
    x: np.ndarray, y: np.ndarray, d: np.ndarray, jacobian: bool = False
) -> tuple[np.ndarray, ...]:
    """OpenCV distortion of normalised coordinates, optionally with its 2x2 Jacobian.

    ``d`` is the 8-vector (k1 k2 p1 p2 k3 k4 k5 k6).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = x * x + y * y
    if not jacobian and p1 == p2 == k3 == k4 == k5 == k6 == 0.0:
        # the common two-term radial lens: the terms left out are exact zeros here (the
        # denominator exactly 1), so the result is the full formula's, at half the numpy
        # calls; a renderer or a detector calls this a dozen times a frame on short arrays
        radial = 1.0 + r2 * (k1 + r2 * k2)
        return x * radial, y * radial
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    xy = x * y
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    if not jacobian:
        return xd, yd
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
    dradial = (dnum * den - num * dden) / (den * den)  # d radial / d r²
    j11 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    j12 = 2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    j21 = 2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    j22 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    return xd, yd, j11, j12, j21, j22


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics, lens distortion and floor-to-camera extrinsics of one fixed camera.

    Parameters
    ----------
    camera_matrix
        3x3 K [px].
    dist_coeffs
        OpenCV distortion (k1 k2 p1 p2 [k3 [k4 k5 k6]]); 4, 5 or 8 values.
    image_size
        (width, height) [px].
    rvec, tvec
        Floor → camera: X_cam = R(rvec)·X_floor + tvec, tvec in [m].

    Arrays are copied and made read-only, so a model is a value.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    rvec: np.ndarray
    tvec: np.ndarray
    # derived in __post_init__ and cached (a frozen value never changes, so they never go
    # stale); declared so that tools know them, excluded from the constructor and repr
    _dist8: np.ndarray = field(init=False, repr=False)  # distortion padded to 8 coefficients
    _rotation: np.ndarray = field(init=False, repr=False)  # R(rvec)

    def __post_init__(self) -> None:
        k = _as_float_array(self.camera_matrix, (3, 3), "camera_matrix")
        if not (k[0, 0] > 0 and k[1, 1] > 0 and np.allclose(k[2], (0.0, 0.0, 1.0))):
            raise CameraModelError(
                "camera_matrix must have positive focal lengths and last row (0, 0, 1)"
            )
        dist = np.array(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if dist.size not in _SUPPORTED_DIST_LENGTHS:
            raise CameraModelError(f"dist_coeffs must have 4, 5 or 8 values, got {dist.size}")
        dist = _as_float_array(dist, (dist.size,), "dist_coeffs")
        try:
            width, height = (int(v) for v in self.image_size)
        except (TypeError, ValueError) as exc:
            raise CameraModelError(
                f"image_size must be (width, height), got {self.image_size!r}"
            ) from exc
        if width <= 0 or height <= 0:
            raise CameraModelError(f"image_size must be positive, got {(width, height)}")
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", dist)
        object.__setattr__(self, "image_size", (width, height))
        object.__setattr__(self, "rvec", _as_float_array(self.rvec, (3,), "rvec"))
        object.__setattr__(self, "tvec", _as_float_array(self.tvec, (3,), "tvec"))
        d8 = np.zeros(8)
        d8[: dist.size] = dist
        d8.setflags(write=False)
        rot = cv2.Rodrigues(self.rvec)[0]
        rot.setflags(write=False)
        object.__setattr__(self, "_dist8", d8)
        object.__setattr__(self, "_rotation", rot)

    # ----------------------------------------------------------------- properties
    @property
    def rotation(self) -> np.ndarray:
        """R (3x3), floor → camera."""
        return self._rotation

    @property
    def camera_centre_m(self) -> np.ndarray:
        """Optical centre in the floor frame [m], C = −Rᵀ t."""
        return -self.rotation.T @ self.tvec

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    # ----------------------------------------------------------------- mapping
    def distort_normalised(self, xy: np.ndarray) -> np.ndarray:
        """(N,2) ideal normalised coordinates → (N,2) distorted pixels."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        xd, yd = _distort(xy[:, 0], xy[:, 1], self._dist8)
        k = self.camera_matrix
        u = k[0, 0] * xd + k[0, 2] if k[0, 1] == 0.0 else k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
        v = k[1, 1] * yd + k[1, 2]
        return np.stack([u, v], axis=1)

    def project(self, points_floor_m: np.ndarray) -> np.ndarray:
        """Floor points (N,3) [m] → distorted pixels (N,2).

        Points at or behind the camera plane (Z_cam ≤ 0) come back as NaN. Matches
        ``cv2.projectPoints`` for every point in front of the camera.
        """
        pts = np.asarray(points_floor_m, dtype=np.float64).reshape(-1, 3)
        cam = pts @ self.rotation.T + self.tvec
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = cam[:, :2] / z[:, None]
        xy[z <= 0.0] = np.nan
        return self.distort_normalised(xy)

    def undistort_pixels(self, px: np.ndarray) -> np.ndarray:
        """Distorted pixels (N,2) → ideal normalised coordinates (N,2), (X_c/Z_c, Y_c/Z_c).

        Newton's method on the distortion model, to a residual far below 1e-6 px. A pixel
        where it does not converge (far outside the image of a strongly distorting lens,
        where the model folds over) comes back as NaN.
        """
        px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        k = self.camera_matrix
        # distorted normalised coordinates: invert K (upper triangular, skew allowed)
        yd = (px[:, 1] - k[1, 2]) / k[1, 1]
        xd = (px[:, 0] - k[0, 2] - k[0, 1] * yd) / k[0, 0]
        x = xd.copy()
        y = yd.copy()
        d8 = self._dist8
        done = np.zeros(x.shape, dtype=bool)
        for _ in range(_NEWTON_MAX_ITER):
            fx_, fy_, j11, j12, j21, j22 = _distort(x, y, d8, jacobian=True)
            rx = fx_ - xd
            ry = fy_ - yd
            done = rx * rx + ry * ry < _NEWTON_TOL
            if np.all(done | ~np.isfinite(rx)):
                break
            det = j11 * j22 - j12 * j21
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (j22 * rx - j12 * ry) / det
                dy = (j11 * ry - j21 * rx) / det
            # limit the step so a poor start under strong distortion cannot jump to a fold
            step = np.hypot(dx, dy)
            scale = np.minimum(1.0, 0.5 * (1.0 + np.hypot(x, y)) / np.maximum(step, 1e-300))
            x = np.where(done, x, x - scale * dx)
            y = np.where(done, y, y - scale * dy)
        out = np.stack([x, y], axis=1)
        out[~done] = np.nan
        return out

    def rays_floor(self, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N,2) → (origin (3,), unit directions (N,3)) in the floor frame."""
        xy = self.undistort_pixels(px)
        d_cam = np.column_stack([xy, np.ones(len(xy))])
        d_floor = d_cam @ self.rotation  # row-wise Rᵀ d
        d_floor /= np.linalg.norm(d_floor, axis=1, keepdims=True)
        return self.camera_centre_m, d_floor

    def intersect_plane(self, px: np.ndarray, height_m: float = 0.0) -> np.ndarray:
        """Pixels (N,2) → floor-frame points (N,3) on the horizontal plane z = height_m.

        Rays parallel to the plane or pointing away from it give NaN rows.
        """
        origin, dirs = self.rays_floor(px)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (height_m - origin[2]) / dirs[:, 2]
        s[~(s > 0.0)] = np.nan
        pts = origin + s[:, None] * dirs
        pts[:, 2] = np.where(np.isnan(s), np.nan, height_m)
        return pts

    # ----------------------------------------------------------------- builders
    def with_extrinsics(self, rvec: np.ndarray, tvec: np.ndarray) -> CameraModel:
        """The same intrinsics with another floor → camera pose."""
        return CameraModel(self.camera_matrix, self.dist_coeffs, self.image_size, rvec, tvec)

    def intrinsics_equal(self, other: CameraModel) -> bool:
        """True if K, distortion and image size agree exactly."""
        return (
            self.image_size == other.image_size
            and np.array_equal(self.camera_matrix, other.camera_matrix)
            and np.array_equal(self._dist8, other._dist8)
        )

    @classmethod
    def looking_at(
        cls,
        position_m: tuple[float, float, float],
        *,
        tilt_rad: float = 0.0,
        yaw_rad: float = math.pi / 2.0,
        focal_px: float = 900.0,
        image_size: tuple[int, int] = (1280, 720),
        dist_coeffs: np.ndarray | tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0),
        principal_point_px: tuple[float, float] | None = None,
        aspect: float = 1.0,
    ) -> CameraModel:
        """A camera at ``position_m`` above the floor, looking down, tilted by ``tilt_rad``.

        Parameters
        ----------
        position_m
            Optical centre (x, y, z) in the floor frame [m], z > 0.
        tilt_rad
            Angle of the optical axis from straight down; 0 looks at the floor vertically.
        yaw_rad
            Floor heading the camera tilts toward, which is also the image's "up". The
            default π/2 puts floor +x to the image right and +y to the image top.
        focal_px
            fx [px]; fy = aspect·fx.
        image_size
            (width, height) [px].
        dist_coeffs
            OpenCV distortion coefficients.
        principal_point_px
            (cx, cy) [px]; the image centre by default.
        """
        if not 0.0 <= tilt_rad < math.pi / 2.0:
            raise CameraModelError(f"tilt_rad must be in [0, π/2), got {tilt_rad}")
        w, h = image_size
        cx, cy = (
            principal_point_px
            if principal_point_px is not None
            else (
                (w - 1) / 2.0,
                (h - 1) / 2.0,
            )
        )
        ct, st = math.cos(tilt_rad), math.sin(tilt_rad)
        cy_, sy_ = math.cos(yaw_rad), math.sin(yaw_rad)
        z_axis = np.array([st * cy_, st * sy_, -ct])  # optical axis
        y_axis = np.array([-ct * cy_, -ct * sy_, -st])  # image down
        x_axis = np.cross(y_axis, z_axis)  # image right
        rot = np.vstack([x_axis, y_axis, z_axis])
        centre = np.asarray(position_m, dtype=np.float64).reshape(3)
        rvec = cv2.Rodrigues(rot)[0].reshape(3)
        tvec = -rot @ centre
        k = np.array([[focal_px, 0.0, cx], [0.0, aspect * focal_px, cy], [0.0, 0.0, 1.0]])
        return cls(k, np.asarray(dist_coeffs, dtype=np.float64), (w, h), rvec, tvec)
