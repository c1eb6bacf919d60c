"""The pose covariance's Jacobian is exact, and agrees with central differences through the
square fit (the way it was computed before: sixteen refits per frame, kept here as the
reference) to far better than the covariance is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.calibration.uncertainty import floor_covariance
from wmrtrack.control.types import wrap_angle
from wmrtrack.vision.marker import (
    MarkerDetection,
    MarkerQuality,
    fit_square,
    fit_square_jacobian,
    robot_pose_from_marker,
)
from wmrtrack.vision.pose_uncertainty import pose_uncertainty

_STEP_M = 1e-6  # the reference's central-difference step [m]
_SPECS = [
    MarkerSpec(),
    MarkerSpec(size_m=0.05, offset_m=(0.07, -0.03), yaw_rad=math.radians(90.0)),
    MarkerSpec(size_m=0.12, offset_m=(-0.1, 0.04), yaw_rad=math.radians(-150.0)),
]
_UNIT = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]])


def _camera() -> CameraModel:
    return CameraModel.looking_at(
        (0.0, -1.0, 2.2), tilt_rad=math.radians(15.0), dist_coeffs=(-0.1, 0.03, 0.0, 0.0, 0.0)
    )


def _detection(rng: np.random.Generator, spec: MarkerSpec, camera: CameraModel):
    """A marker somewhere in view, its corners off the square by up to a millimetre."""
    centre = rng.uniform([-0.8, -0.2], [0.8, 0.8])
    theta = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(theta), math.sin(theta)
    xy = _UNIT * spec.size_m @ np.array([[c, s], [-s, c]]) + centre
    xy += rng.normal(0.0, 3e-4, xy.shape)
    floor = np.column_stack([xy, np.full(4, spec.height_m)])
    fit_centre, fit_theta, residual = fit_square(xy, spec.size_m)
    return MarkerDetection(
        marker_id=spec.marker_id,
        pose=robot_pose_from_marker(fit_centre, fit_theta, spec),
        centre_m=(float(fit_centre[0]), float(fit_centre[1])),
        marker_heading_rad=fit_theta,
        corners_px=camera.project(floor),
        corners_floor_m=floor,
        quality=MarkerQuality(residual_m=residual, size_px=30.0),
        t_s=0.0,
    )


def _reference_pose(xy: np.ndarray, spec: MarkerSpec, heading_ref: float) -> np.ndarray:
    centre, theta, _ = fit_square(xy.reshape(4, 2), spec.size_m)
    pose = robot_pose_from_marker(centre, theta, spec)
    return np.array([pose.x_m, pose.y_m, heading_ref + wrap_angle(pose.heading_rad - heading_ref)])


def _reference_covariance(det, spec, camera, calibration_covariance) -> np.ndarray:
    """pose_uncertainty as it was: G by central differences, sixteen square fits."""
    xy = np.asarray(det.corners_floor_m, np.float64)[:, :2].reshape(-1)
    ref = det.pose.heading_rad
    g = np.zeros((3, 8))
    for j in range(8):
        d = np.zeros(8)
        d[j] = _STEP_M
        g[:, j] = (_reference_pose(xy + d, spec, ref) - _reference_pose(xy - d, spec, ref)) / (
            2 * _STEP_M
        )
    cov = 4.0 * det.quality.residual_m**2 / 5.0 * np.eye(8)
    if calibration_covariance is not None:
        cov = cov + floor_covariance(camera, calibration_covariance, det.corners_px, spec.height_m)
    return g @ cov @ g.T


def _calibration_covariance(rng: np.random.Generator, camera: CameraModel) -> np.ndarray:
    """A plausible Σ of (θ, ω, t): ~1 px of focal length and centre, 1e-3 of distortion,
    1 mrad and 1 mm of pose, correlated."""
    sd = np.concatenate([[1.0, 1.0, 0.5, 0.5], np.full(camera.dist_coeffs.size, 1e-3)])
    sd = np.concatenate([sd, np.full(3, 1e-3), np.full(3, 1e-3)])
    a = rng.normal(size=(len(sd), len(sd)))
    corr = a @ a.T + len(sd) * np.eye(len(sd))
    corr /= np.sqrt(np.outer(np.diag(corr), np.diag(corr)))
    return corr * np.outer(sd, sd)


@pytest.mark.parametrize("spec", _SPECS)
@pytest.mark.parametrize("with_calibration", [False, True])
def test_covariance_agrees_with_central_differences(spec, with_calibration):
    rng = np.random.default_rng(7)
    camera = _camera()
    for _ in range(8):
        det = _detection(rng, spec, camera)
        cal = _calibration_covariance(rng, camera) if with_calibration else None
        got = pose_uncertainty(det, spec, camera, cal).covariance
        want = _reference_covariance(det, spec, camera, cal)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def test_square_fit_jacobian_is_its_derivative():
    rng = np.random.default_rng(3)
    for _ in range(20):
        size = rng.uniform(0.02, 0.2)
        theta = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(theta), math.sin(theta)
        xy = _UNIT * size @ np.array([[c, s], [-s, c]]) + rng.uniform(-2.0, 2.0, 2)
        xy = (xy + rng.normal(0.0, 0.02 * size, xy.shape)).reshape(-1)
        numeric = np.zeros((3, 8))
        for j in range(8):
            d = np.zeros(8)
            d[j] = 1e-7
            (cp, tp, _), (cm, tm, _) = fit_square(xy + d, size), fit_square(xy - d, size)
            numeric[:2, j] = (cp - cm) / 2e-7
            numeric[2, j] = wrap_angle(tp - tm) / 2e-7
        exact = fit_square_jacobian(xy, size)
        np.testing.assert_allclose(exact, numeric, rtol=1e-6, atol=1e-6 * np.abs(exact).max())
