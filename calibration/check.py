"""Has the camera moved since it was calibrated? Known floor points, measured through the
calibration: the floor board back where `calibrate floor` saw it, or the fixed floor
markers that `calibrate floor` recorded (calibration/floor_markers.py).

Two figures: the reprojection error [px] of the known points, and the floor error [mm]: the
detected points mapped to the floor (z = 0) against their known floor positions, RMS, and
the largest error of a distance between two of them. A camera shifted by d moves the
mapped points by about d; turned by α, by about depth · α (2.3 m · 0.2° ≈ 8 mm).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from wmrtrack.calibration.boards import BOARD_TO_FLOOR_ON_FLOOR, BoardDetection
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.floor_markers import FloorMarkers


@dataclass(frozen=True)
class CheckResult:
    n_corners: int
    reprojection_rms_px: float
    floor_rms_mm: float  # mapped corners vs their known floor positions
    distance_error_max_mm: float  # largest |measured − known| distance between two corners
    tolerance_mm: float
    tolerance_px: float  # tolerance_mm seen at the known points' depth
    # floor markers only: (id, floor RMS [mm]) of each marker, so that one marker knocked
    # out of place shows as one, where a moved camera moves them all
    per_marker_mm: tuple[tuple[int, float], ...] = ()

    @property
    def moved(self) -> bool:
        return not (
            self.reprojection_rms_px <= self.tolerance_px and self.floor_rms_mm <= self.tolerance_mm
        )


def _compare(
    camera: CameraModel, obj: np.ndarray, img: np.ndarray, tolerance_mm: float
) -> tuple[CheckResult, np.ndarray]:
    """Known floor points (N, 3) against where the image (N, 2) [px] puts them; also each
    point's floor error (N,) [m]."""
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
    result = CheckResult(len(img), reproj, floor_rms, dist_max, tolerance_mm, tol_px)
    return result, np.linalg.norm(err, axis=1)


def check_floor_board(
    camera: CameraModel, detection: BoardDetection, tolerance_mm: float
) -> CheckResult:
    """Compare the floor board's corners with the calibration (board at its calibrated place)."""
    obj = detection.object_points_m @ BOARD_TO_FLOOR_ON_FLOOR.T  # board → floor frame
    return _compare(camera, obj, detection.image_points_px, tolerance_mm)[0]


def check_floor_markers(
    camera: CameraModel,
    detected_px: Mapping[int, np.ndarray],
    recorded: FloorMarkers,
    tolerance_mm: float,
) -> CheckResult:
    """Compare the recorded floor markers with where ``camera`` sees them now.

    Parameters
    ----------
    detected_px
        Marker id → its four corners (4, 2) [px] in ArUco order, as detected in the image;
        ids that were not recorded are ignored.
    recorded
        The markers' corners on the floor, as `calibrate floor` measured them.

    Raises
    ------
    ValueError
        None of the recorded markers is among ``detected_px``.
    """
    ids = [i for i in recorded.ids if i in detected_px]
    if not ids:
        raise ValueError(
            "none of the recorded floor markers "
            f"({', '.join(map(str, recorded.ids))}) is among the detected ones"
        )
    obj = np.vstack([recorded.corners_of(i) for i in ids])
    img = np.vstack([np.asarray(detected_px[i], np.float64).reshape(4, 2) for i in ids])
    result, err_m = _compare(camera, obj, img, tolerance_mm)
    per_marker = tuple(
        (i, 1e3 * float(np.sqrt(np.mean(err_m[4 * k : 4 * k + 4] ** 2)))) for k, i in enumerate(ids)
    )
    return replace(result, per_marker_mm=per_marker)
