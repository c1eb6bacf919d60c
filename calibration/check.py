"""Has the camera moved since it was calibrated? The floor board, back where `calibrate floor`
saw it, measured through the calibration.

Two figures: the reprojection error [px] of the board's known corners, and the floor error
[mm]: the detected corners mapped to the floor (z = 0) against where the board's corners are
in the floor frame, RMS, and the largest error of a distance between two board points.
A camera shifted by d moves the mapped corners by about d; turned by α, by about
depth · α (2.3 m · 0.2° ≈ 8 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmrtrack.calibration.boards import BOARD_TO_FLOOR_ON_FLOOR, BoardDetection
from wmrtrack.calibration.camera import CameraModel


@dataclass(frozen=True)
class CheckResult:
    n_corners: int
    reprojection_rms_px: float
    floor_rms_mm: float  # mapped corners vs their known floor positions
    distance_error_max_mm: float  # largest |measured − known| distance between two corners
    tolerance_mm: float
    tolerance_px: float  # tolerance_mm seen at the board's depth

    @property
    def moved(self) -> bool:
        return not (
            self.reprojection_rms_px <= self.tolerance_px and self.floor_rms_mm <= self.tolerance_mm
        )


def check_floor_board(
    camera: CameraModel, detection: BoardDetection, tolerance_mm: float
) -> CheckResult:
    """Compare the floor board's corners with the calibration (board at its calibrated place)."""
    obj = detection.object_points_m @ BOARD_TO_FLOOR_ON_FLOOR.T  # board → floor frame
    img = detection.image_points_px
    proj = camera.project(obj)
    reproj = float(np.sqrt(np.mean(np.sum((proj - img) ** 2, axis=1))))
    mapped = camera.intersect_plane(img, 0.0)[:, :2]
    err = mapped - obj[:, :2]
    floor_rms = 1e3 * float(np.sqrt(np.nanmean(np.sum(err * err, axis=1))))
    d_meas = np.linalg.norm(mapped[:, None] - mapped[None], axis=2)
    d_true = np.linalg.norm(obj[:, None, :2] - obj[None, :, :2], axis=2)
    dist_max = 1e3 * float(np.nanmax(np.abs(d_meas - d_true)))
    depth = float(np.median((obj @ camera.rotation.T + camera.tvec)[:, 2]))
    tol_px = tolerance_mm * 1e-3 * camera.fx / depth
    return CheckResult(len(img), reproj, floor_rms, dist_max, tolerance_mm, tol_px)
