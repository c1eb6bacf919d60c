"""Has the camera moved? The recorded fixed floor markers in an image against the
calibration, for `calibrate check` and for `run` before it arms (the geometry is
calibration/check.py, the detection vision/floor_markers.py)."""

from __future__ import annotations

import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.check import CheckResult, check_floor_markers
from wmrtrack.calibration.floor_markers import FloorMarkers
from wmrtrack.vision.floor_markers import find_floor_markers


def check_against_floor_markers(
    camera: CameraModel, markers: FloorMarkers, image: np.ndarray, tolerance_mm: float
) -> CheckResult | None:
    """The recorded floor markers in ``image`` against ``camera``; None when none of them is
    in view (a marker seen twice is not used: which of the two was recorded is unknowable)."""
    seen = find_floor_markers(image, camera, markers.dictionary, markers.ids)
    if not seen.corners_px:
        return None
    return check_floor_markers(camera, seen.corners_px, markers, tolerance_mm)


def check_figures(r: CheckResult) -> str:
    """A check's figures on one line."""
    return (
        f"reprojection RMS {r.reprojection_rms_px:.3f} px "
        f"(tolerance {r.tolerance_px:.3f} px), floor error RMS {r.floor_rms_mm:.2f} mm "
        f"(tolerance {r.tolerance_mm:g} mm), largest distance error "
        f"{r.distance_error_max_mm:.2f} mm"
    )


def marker_ids(ids) -> str:
    return ", ".join(map(str, ids))
