"""A calibrated camera knocked: shifted and turned, for the tests of `calibrate check` and
of the fixed floor markers."""

from __future__ import annotations

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel


def moved(cam: CameraModel, shift_m=(0.0, 0.0, 0.0), turn_rad=(0.0, 0.0, 0.0)) -> CameraModel:
    """The camera shifted in the floor frame and turned about its own axes."""
    rot = cv2.Rodrigues(np.asarray(turn_rad, float))[0] @ cam.rotation
    centre = cam.camera_centre_m + np.asarray(shift_m)
    return cam.with_extrinsics(cv2.Rodrigues(rot)[0].reshape(3), -rot @ centre)
