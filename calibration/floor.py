"""Floor extrinsics from one view of a board lying face up on the floor.

The floor frame is the board's, turned half a turn about x so that z points up
(calibration/boards.py): X_cam = R_board·D·X_floor + t_board with D = diag(1, −1, −1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import BOARD_TO_FLOOR_ON_FLOOR, BoardDetection
from wmrtrack.calibration.camera import CameraModel, CameraModelError
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.uncertainty import floor_joint_covariance

# corners whose spread across their main direction is below this fraction of the spread
# along it lie on one line (a row of a mostly hidden board): their pose turns about that line
_MIN_SPREAD_RATIO = 0.02


@dataclass(frozen=True)
class FloorResult:
    camera: CameraModel  # the intrinsics with the floor extrinsics
    rms_px: float
    camera_height_m: float
    # Σ of (θ, ω, t) (calibration/uncertainty.py), when the intrinsics' Σ_θ was given
    covariance: np.ndarray | None = None
    sigma_px: float = 0.0  # the fit's residual σ per coordinate [px]


def floor_extrinsics(
    intrinsics: CameraModel,
    detection: BoardDetection,
    intrinsics_covariance: np.ndarray | None = None,
) -> FloorResult:
    """The floor → camera pose from a floor board's corners, and its reprojection RMS.

    With the intrinsics' covariance Σ_θ also the joint covariance of (θ, floor pose).
    """
    if len(detection.ids) < 4:
        raise CalibrationError(f"floor board: {len(detection.ids)} corners found, need 4")
    obj, img = detection.object_points_m, detection.image_points_px
    n = len(detection.ids)
    spread = np.linalg.svd(obj[:, :2] - obj[:, :2].mean(axis=0), compute_uv=False)
    if spread[1] < _MIN_SPREAD_RATIO * spread[0]:
        raise CalibrationError(
            f"floor board: the {n} corners found lie on one line, which leaves the board's "
            "pose undetermined; show more of the board"
        )
    k, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok or not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
        raise CalibrationError(f"floor board: no pose fits its {n} corners")
    rvec, tvec = cv2.solvePnPRefineLM(
        obj,
        img,
        k,
        dist,
        rvec,
        tvec,
        (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12),
    )
    if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
        raise CalibrationError(f"floor board: the pose of its {n} corners does not converge")
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
    err = proj.reshape(-1, 2) - img
    rms = float(np.sqrt(np.mean(np.sum(err * err, axis=1))))
    # X_board = D X_floor with D its own inverse
    r_floor = cv2.Rodrigues(rvec)[0] @ BOARD_TO_FLOOR_ON_FLOOR
    try:
        cam = intrinsics.with_extrinsics(cv2.Rodrigues(r_floor)[0].reshape(3), tvec.reshape(3))
    except CameraModelError as exc:  # a degenerate pose the checks above did not catch
        raise CalibrationError(f"floor board: unusable pose ({exc})") from exc
    height = float(cam.camera_centre_m[2])
    if height <= 0:
        raise CalibrationError(
            "floor board: the camera comes out below the floor; is the board face down?"
        )
    if intrinsics_covariance is None:
        return FloorResult(cam, rms, height)
    obj_floor = obj @ BOARD_TO_FLOOR_ON_FLOOR.T
    cov, sigma = floor_joint_covariance(cam, intrinsics_covariance, obj_floor, img)
    return FloorResult(cam, rms, height, cov, sigma)


def _placement_points(obj_board: np.ndarray, placement: np.ndarray) -> np.ndarray:
    """Board corners (N,3) of a board lying at (x, y, yaw) in the floor frame."""
    c, s = np.cos(placement[2]), np.sin(placement[2])
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return obj_board @ (rz @ BOARD_TO_FLOOR_ON_FLOOR).T + np.array([*placement[:2], 0.0])


def refine_floor_jointly(
    intrinsics: CameraModel,
    detections: list[BoardDetection],
    intrinsics_covariance: np.ndarray | None = None,
    iterations: int = 15,
) -> tuple[FloorResult, np.ndarray]:
    """One floor pose from the board laid at several places on the floor.

    The floor frame is the first placement's; every other placement is an unknown
    (x, y, yaw) on the same plane. Gauss–Newton on the reprojection of all corners over the
    camera pose (a small rotation and shift, as in calibration/uncertainty.py) and the
    placements, started from each placement's own fit. Returns the result (its covariance
    as :func:`floor_extrinsics`'s, from all placements) and the placements (K-1, 3).
    """
    from wmrtrack.calibration.uncertainty import _jacobian, _steps, perturbed

    first = floor_extrinsics(intrinsics, detections[0])
    cam = first.camera
    placements = []
    for det in detections[1:]:
        other = floor_extrinsics(intrinsics, det).camera
        rel = cam.rotation.T @ other.rotation  # placement's board-floor frame → floor
        shift = cam.rotation.T @ (other.tvec - cam.tvec)
        placements.append([shift[0], shift[1], np.arctan2(rel[1, 0], rel[0, 0])])
    k = len(placements)
    params = np.array(placements, dtype=np.float64).reshape(-1)
    img = np.vstack([d.image_points_px for d in detections]).reshape(-1)
    p_int = 4 + cam.dist_coeffs.size

    def residuals(model: CameraModel, pl: np.ndarray) -> np.ndarray:
        pts = [detections[0].object_points_m @ BOARD_TO_FLOOR_ON_FLOOR.T]
        pts += [
            _placement_points(d.object_points_m, pl[3 * i : 3 * i + 3])
            for i, d in enumerate(detections[1:])
        ]
        return model.project(np.vstack(pts)).reshape(-1) - img

    def f(delta: np.ndarray) -> np.ndarray:  # delta: pose (6) + placements (3k)
        return residuals(
            perturbed(cam, np.concatenate([np.zeros(p_int), delta[:6]])), params + delta[6:]
        )

    steps = np.full(6 + 3 * k, 1e-7)
    for _ in range(iterations):
        r = f(np.zeros(6 + 3 * k))
        j = _jacobian(f, 6 + 3 * k, steps)
        step = np.linalg.lstsq(j, -r, rcond=None)[0]
        cam = perturbed(cam, np.concatenate([np.zeros(p_int), step[:6]]))
        params = params + step[6:]
        if np.linalg.norm(step) < 1e-12:
            break
    r = f(np.zeros(6 + 3 * k))
    rms = float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2))
    height = float(cam.camera_centre_m[2])
    result = FloorResult(cam, rms, height)
    if intrinsics_covariance is not None:
        # Σ as floor_joint_covariance, with the placements as further nuisance parameters
        j_pose = _jacobian(f, 6 + 3 * k, steps)

        def g(d_theta: np.ndarray) -> np.ndarray:
            return residuals(perturbed(cam, np.concatenate([d_theta, np.zeros(6)])), params)

        j_theta = _jacobian(g, p_int, _steps(intrinsics_covariance))
        sigma2 = float(r @ r) / max(len(r) - 6 - 3 * k, 1)
        info_inv = np.linalg.inv(j_pose.T @ j_pose)
        a = (-info_inv @ j_pose.T @ j_theta)[:6]
        s = intrinsics_covariance
        cov = np.zeros((p_int + 6, p_int + 6))
        cov[:p_int, :p_int] = s
        cov[p_int:, :p_int] = a @ s
        cov[:p_int, p_int:] = s @ a.T
        cov[p_int:, p_int:] = a @ s @ a.T + sigma2 * info_inv[:6, :6]
        result = FloorResult(cam, rms, height, cov, float(np.sqrt(sigma2)))
    return result, params.reshape(k, 3)
