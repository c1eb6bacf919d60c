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
