"""How well a marker detection knows the robot's pose: the calibration's share and the
corners' own noise, propagated to (x, y, φ).

The four corners' floor points on z = h have the calibration's joint covariance Σ_c (8×8,
:func:`wmrtrack.calibration.uncertainty.floor_covariance`); the square fit and the mount
offset map them to the pose, with Jacobian G (3×8, in closed form as the fit is: sixteen
refits for central differences cost a third of the marker's measurement per frame). The
corner noise is estimated from the fit's own residual: with 8 coordinates and 3 fitted
values the RMS corner residual r gives σ² = 4 r² / 5 per coordinate. Then

.. math:: \\Sigma_q = G (\\Sigma_c + \\sigma^2 I) G^T
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.calibration.uncertainty import floor_covariance
from wmrtrack.vision.marker import MarkerDetection, fit_square, fit_square_jacobian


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


def _pose_jacobian(corners_xy: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """∂(x, y, φ)/∂(corners' x, y), (3, 8): the square fit's, then the mount offset's.

    The axle centre is the marker centre less R(φ)·offset with φ = θ − yaw, so a turn of
    the fit moves it by ∂R(φ)/∂φ·offset as well.
    """
    _, theta, _ = fit_square(corners_xy, spec.size_m)
    heading = theta - spec.yaw_rad
    c, s = math.cos(heading), math.sin(heading)
    ox, oy = spec.offset_m
    mount = np.array([[1.0, 0.0, s * ox + c * oy], [0.0, 1.0, s * oy - c * ox], [0.0, 0.0, 1.0]])
    return mount @ fit_square_jacobian(corners_xy, spec.size_m)


def pose_uncertainty(
    det: MarkerDetection,
    spec: MarkerSpec,
    camera: CameraModel,
    calibration_covariance: np.ndarray | None,
) -> PoseUncertainty:
    """The covariance of the detection's pose (calibration share zero when its Σ is None)."""
    g = _pose_jacobian(np.asarray(det.corners_floor_m, np.float64)[:, :2], spec)
    sigma2 = 4.0 * det.quality.residual_m**2 / 5.0
    cov_c = sigma2 * np.eye(8)
    if calibration_covariance is not None:
        cov_c = cov_c + floor_covariance(
            camera, calibration_covariance, det.corners_px, spec.height_m
        )
    return PoseUncertainty(g @ cov_c @ g.T)
