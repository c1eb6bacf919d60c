"""How well a calibration knows the camera, and what that means on the floor.

First-order (Gauss–Newton) covariance propagation, as in Hartley & Zisserman §5.2 and
mrcal's "projection uncertainty":

* intrinsics θ = (fx fy cx cy, distortion…) in OpenCV's ``stdDeviationsIntrinsics`` order:
  Σ_θ = σ² (JᵀJ)⁻¹ over the whole intrinsics fit (θ and every view's pose), marginalised
  to θ, with J the reprojection Jacobian OpenCV's ``projectPoints`` returns and σ² the
  residual variance per coordinate;
* the floor pose p = (ω, t), a small rotation ω applied on the left of R and a shift of t:
  p̂ is fitted with θ̂ fixed, so it moves with θ (A = −(J_pᵀJ_p)⁻¹J_pᵀJ_θ) and has its own
  noise σ_f² (J_pᵀJ_p)⁻¹. The joint covariance of (θ, p) is

.. math::
    \\Sigma = \\begin{pmatrix} \\Sigma_\\theta & \\Sigma_\\theta A^T \\\\
              A \\Sigma_\\theta & A \\Sigma_\\theta A^T + \\sigma_f^2 (J_p^T J_p)^{-1}
              \\end{pmatrix}

* a pixel's floor point X(θ, p) on the plane z = h has covariance J_X Σ J_Xᵀ (2×2), with
  J_X by central differences through :class:`CameraModel`.

σ² and σ_f² are the residual variances with the fits' own degrees of freedom: 2N − P − 6V
for the intrinsics (N corners, V views, each with its pose) and 2N − 6 for the floor board.
Corner errors are taken as independent. A detector's error on a view is not (on rendered
views findChessboardCornersSB's is mostly a bias set by the view's pose, up to 0.09 px of
it a shift of the whole view), but the part of a view's error that a change of its own pose
explains moves only that pose, not θ: by the Frisch–Waugh–Lovell theorem
δθ = (J_θᵀMJ_θ)⁻¹J_θᵀM e with M = I − J_v(J_vᵀJ_v)⁻¹J_vᵀ the projection off the view's pose
columns J_v, and M e = 0 for such an e. What is left of it shows in the residuals, and so in
σ² (benchmarks/bench_calibration.py measures the result against the truth).

Pure math: no I/O. mrcal does this too but does not install from this project's package
index (no distribution for this platform), so the propagation is written here with OpenCV's
Jacobians and numeric ones through the model.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel

N_POSE = 6  # floor pose perturbation: ω (3, rad, left of R), t (3, m)
_INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def intrinsic_names(n_dist: int) -> tuple[str, ...]:
    """Names of θ in OpenCV's stdDeviationsIntrinsics order."""
    return _INTRINSIC_NAMES[: 4 + n_dist]


def perturbed(camera: CameraModel, delta: np.ndarray) -> CameraModel:
    """The model with θ + δθ and the pose moved by (ω, t); len(δ) = P or P + 6."""
    nd = camera.dist_coeffs.size
    p = 4 + nd
    k = np.array(camera.camera_matrix, dtype=np.float64)
    k[0, 0] += delta[0]
    k[1, 1] += delta[1]
    k[0, 2] += delta[2]
    k[1, 2] += delta[3]
    dist = camera.dist_coeffs + delta[4:p]
    rvec, tvec = camera.rvec, camera.tvec
    if len(delta) > p:
        rot = cv2.Rodrigues(np.asarray(delta[p : p + 3], dtype=np.float64))[0] @ camera.rotation
        rvec = cv2.Rodrigues(rot)[0].reshape(3)
        tvec = camera.tvec + delta[p + 3 : p + 6]
    return CameraModel(k, dist, camera.image_size, rvec, tvec)


def _steps(cov: np.ndarray) -> np.ndarray:
    """Central-difference steps: a thousandth of each parameter's standard deviation."""
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return np.where(sd > 0, 1e-3 * sd, 1e-9)


def _jacobian(f, n: int, steps: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(n):
        d = np.zeros(n)
        d[j] = steps[j]
        cols.append((f(d) - f(-d)) / (2.0 * steps[j]))
    return np.stack(cols, axis=-1)


def intrinsics_covariance(
    object_points: Sequence[np.ndarray],
    image_points: Sequence[np.ndarray],
    camera_matrix: np.ndarray,
    dist_coeffs: np.ndarray,
    rvecs: Sequence[np.ndarray],
    tvecs: Sequence[np.ndarray],
) -> tuple[np.ndarray, float]:
    """Σ_θ (P×P) of a multi-view intrinsics fit and its residual σ [px] per coordinate.

    Assumes zero skew (OpenCV's default); θ is fx fy cx cy and the distortion vector as
    given (5 or 8 values as calibrated).
    """
    dist = np.asarray(dist_coeffs, dtype=np.float64).reshape(-1)
    p = 4 + dist.size
    n_views = len(object_points)
    blocks, residuals = [], []
    for i, (obj, img) in enumerate(zip(object_points, image_points, strict=True)):
        proj, jac = cv2.projectPoints(
            np.asarray(obj, np.float64), rvecs[i], tvecs[i], camera_matrix, dist
        )
        residuals.append((proj.reshape(-1, 2) - np.asarray(img).reshape(-1, 2)).reshape(-1))
        row = np.zeros((jac.shape[0], p + 6 * n_views))
        row[:, :p] = jac[:, 6 : 6 + p]
        row[:, p + 6 * i : p + 6 * i + 6] = jac[:, :6]
        blocks.append(row)
    j = np.vstack(blocks)
    r = np.concatenate(residuals)
    dof = max(len(r) - j.shape[1], 1)
    sigma2 = float(r @ r) / dof
    cov = sigma2 * np.linalg.pinv(j.T @ j)
    return cov[:p, :p], float(np.sqrt(sigma2))


def floor_joint_covariance(
    camera: CameraModel,
    intrinsics_cov: np.ndarray,
    object_points_floor_m: np.ndarray,
    image_points_px: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Σ of (θ, ω, t), (P+6)×(P+6), for a floor pose fitted to these board corners.

    ``object_points_floor_m`` are the corners in the floor frame (z = 0), ``camera`` the
    fitted model. Returns Σ and the fit's residual σ [px] per coordinate.
    """
    obj = np.asarray(object_points_floor_m, np.float64).reshape(-1, 3)
    img = np.asarray(image_points_px, np.float64).reshape(-1, 2)
    p = 4 + camera.dist_coeffs.size
    full = np.zeros((p + N_POSE, p + N_POSE))
    full[:p, :p] = intrinsics_cov
    pose_steps = np.full(N_POSE, 1e-7)
    steps = np.concatenate([_steps(intrinsics_cov), pose_steps])

    def proj(d: np.ndarray) -> np.ndarray:
        return perturbed(camera, d).project(obj).reshape(-1)

    jac = _jacobian(proj, p + N_POSE, steps)
    j_theta, j_pose = jac[:, :p], jac[:, p:]
    r = (camera.project(obj) - img).reshape(-1)
    dof = max(len(r) - N_POSE, 1)
    sigma2 = float(r @ r) / dof
    info_inv = np.linalg.inv(j_pose.T @ j_pose)
    a = -info_inv @ j_pose.T @ j_theta
    s_theta = intrinsics_cov
    full[p:, :p] = a @ s_theta
    full[:p, p:] = s_theta @ a.T
    full[p:, p:] = a @ s_theta @ a.T + sigma2 * info_inv
    return full, float(np.sqrt(sigma2))


def floor_covariance(
    camera: CameraModel, covariance: np.ndarray, pixels: np.ndarray, height_m: float = 0.0
) -> np.ndarray:
    """Joint covariance (2N×2N) [m²] of the floor points (x, y) on z = height_m seen at
    ``pixels`` (N,2), from the calibration's covariance (P×P: intrinsics only, the pose
    taken as exact; or (P+6)×(P+6))."""
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    n = covariance.shape[0]
    steps = _steps(covariance)

    def f(d: np.ndarray) -> np.ndarray:
        return perturbed(camera, d).intersect_plane(px, height_m)[:, :2].reshape(-1)

    jac = _jacobian(f, n, steps)
    return jac @ covariance @ jac.T


def point_covariances(
    camera: CameraModel, covariance: np.ndarray, pixels: np.ndarray, height_m: float = 0.0
) -> np.ndarray:
    """Per-point 2×2 covariances (N,2,2) [m²] (the diagonal blocks of floor_covariance,
    without forming the 2N×2N matrix)."""
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    n = covariance.shape[0]
    steps = _steps(covariance)

    def f(d: np.ndarray) -> np.ndarray:
        return perturbed(camera, d).intersect_plane(px, height_m)[:, :2]

    jac = _jacobian(f, n, steps)  # (N, 2, n)
    return np.einsum("kij,jl,kml->kim", jac, covariance, jac)


def ray_sigma_per_m(camera: CameraModel, covariance: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """√trace of the covariance of the normalised ray (x, y) at each pixel: the 1-σ
    sideways uncertainty [m] of a point 1 m in front of the camera (intrinsics only)."""
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    p = covariance.shape[0]
    steps = _steps(covariance)

    def f(d: np.ndarray) -> np.ndarray:
        return perturbed(camera, d).undistort_pixels(px)

    jac = _jacobian(f, p, steps)
    cov = np.einsum("kij,jl,kml->kim", jac, covariance, jac)
    return np.sqrt(np.trace(cov, axis1=1, axis2=2))


def sigma_map(
    camera: CameraModel,
    covariance: np.ndarray,
    height_m: float | None = 0.0,
    step_px: int = 20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """√trace [m] over a pixel grid: (us (W',), vs (H',), sigma (H', W')).

    ``height_m`` None maps the ray uncertainty at 1 m instead (intrinsics only).
    """
    w, h = camera.image_size
    us = np.append(np.arange(0, w, step_px, dtype=np.float64), w - 1)
    vs = np.append(np.arange(0, h, step_px, dtype=np.float64), h - 1)
    uu, vv = np.meshgrid(us, vs)
    px = np.column_stack([uu.ravel(), vv.ravel()])
    if height_m is None:
        s = ray_sigma_per_m(camera, covariance, px)
    else:
        c = point_covariances(camera, covariance, px, height_m)
        s = np.sqrt(np.maximum(np.trace(c, axis1=1, axis2=2), 0.0))
    return us, vs, s.reshape(vv.shape)


def centre_and_worst_corner(
    camera: CameraModel, covariance: np.ndarray, height_m: float | None = 0.0, inset_px=10.0
) -> tuple[float, float]:
    """√trace [m] at the image centre and the largest of the four corners (``inset_px`` in)."""
    w, h = camera.image_size
    px = np.array(
        [
            [(w - 1) / 2, (h - 1) / 2],
            [inset_px, inset_px],
            [w - 1 - inset_px, inset_px],
            [inset_px, h - 1 - inset_px],
            [w - 1 - inset_px, h - 1 - inset_px],
        ]
    )
    if height_m is None:
        s = ray_sigma_per_m(camera, covariance, px)
    else:
        c = point_covariances(camera, covariance, px, height_m)
        s = np.sqrt(np.trace(c, axis1=1, axis2=2))
    return float(s[0]), float(np.nanmax(s[1:]))
