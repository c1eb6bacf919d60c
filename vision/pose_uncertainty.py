"""How well a marker detection knows the robot's pose: the calibration's share and the
corners' own noise, propagated to (x, y, φ).

The four corners' floor points on z = h have the calibration's joint covariance Σ_c (8×8,
:func:`wmrtrack.calibration.uncertainty.floor_covariance`); the square fit and the mount
offset map them to the pose, with Jacobian G (3×8, central differences). The corner noise is
estimated from the fit's own residual: with 8 coordinates and 3 fitted values the RMS
corner residual r gives σ² = 4 r² / 5 per coordinate. Then

.. math:: \\Sigma_q = G (\\Sigma_c + \\sigma^2 I) G^T
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.calibration.uncertainty import floor_covariance
from wmrtrack.vision.marker import MarkerDetection, fit_square, robot_pose_from_marker

_STEP_M = 1e-6  # central-difference step on the corners' floor coordinates [m]


@dataclass(frozen=True)
class PoseUncertainty:
    covariance: np.ndarray  # (3, 3) of (x [m], y [m], φ [rad])

    @property
    def position_covariance_m2(self) -> np.ndarray:
        return self.covariance[:2, :2]

    @property
    def position_sigma_mm(self) -> float:
        """√trace of the 2×2 position covariance [mm]."""
        return 1e3 * math.sqrt(max(float(np.trace(self.covariance[:2, :2])), 0.0))

    @property
    def heading_sigma_deg(self) -> float:
        return math.degrees(math.sqrt(max(float(self.covariance[2, 2]), 0.0)))


def _pose_of(corners_xy: np.ndarray, spec: MarkerSpec, heading_ref: float) -> np.ndarray:
    centre, theta, _ = fit_square(corners_xy.reshape(4, 2), spec.size_m)
    pose = robot_pose_from_marker(centre, theta, spec)
    # keep the heading continuous about the reference (no wrap inside a difference)
    dh = math.remainder(pose.heading_rad - heading_ref, 2.0 * math.pi)
    return np.array([pose.x_m, pose.y_m, heading_ref + dh])


def pose_uncertainty(
    det: MarkerDetection,
    spec: MarkerSpec,
    camera: CameraModel,
    calibration_covariance: np.ndarray | None,
) -> PoseUncertainty:
    """The covariance of the detection's pose (calibration share zero when its Σ is None)."""
    xy = np.asarray(det.corners_floor_m, np.float64)[:, :2].reshape(-1)
    ref = det.pose.heading_rad
    g = np.zeros((3, 8))
    for j in range(8):
        d = np.zeros(8)
        d[j] = _STEP_M
        g[:, j] = (_pose_of(xy + d, spec, ref) - _pose_of(xy - d, spec, ref)) / (2 * _STEP_M)
    sigma2 = 4.0 * det.quality.residual_m**2 / 5.0
    cov_c = sigma2 * np.eye(8)
    if calibration_covariance is not None:
        cov_c = cov_c + floor_covariance(
            camera, calibration_covariance, det.corners_px, spec.height_m
        )
    return PoseUncertainty(g @ cov_c @ g.T)
