"""CameraModel: projection agrees with OpenCV, pixel → plane → pixel is exact, frames are right."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmrtrack.calibration.camera import CameraModel, CameraModelError

LENSES = {
    "none": (0.0, 0.0, 0.0, 0.0, 0.0),
    "mild": (-0.08, 0.02, 0.0005, -0.0003, 0.0),
    "strong": (-0.35, 0.15, 0.001, -0.001, -0.03),
    "rational": (0.2, -0.05, 0.0008, 0.0004, 0.01, 0.45, -0.02, 0.01),
    "pincushion": (0.12, 0.03, 0.0, 0.0, 0.0),
}
SETUPS = [
    ((0.0, 0.0, 1.5), 0.0),
    ((0.3, -1.2, 2.2), math.radians(20)),
    ((-0.5, -2.0, 3.0), math.radians(30)),
]


def _grid(cam: CameraModel, n_u: int = 64, n_v: int = 36) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(0, cam.width - 1, n_u), np.linspace(0, cam.height - 1, n_v))
    return np.column_stack([u.ravel(), v.ravel()])


@pytest.mark.parametrize("lens", sorted(LENSES))
@pytest.mark.parametrize(("position", "tilt"), SETUPS)
@pytest.mark.parametrize("height_m", [0.0, 0.15])
def test_pixel_plane_pixel_round_trip(lens, position, tilt, height_m):
    cam = CameraModel.looking_at(position, tilt_rad=tilt, focal_px=850, dist_coeffs=LENSES[lens])
    px = _grid(cam)
    pts = cam.intersect_plane(px, height_m)
    assert not np.isnan(pts).any(), "every pixel of a physical lens has a ray to the floor"
    np.testing.assert_allclose(pts[:, 2], height_m)
    err = np.abs(cam.project(pts) - px).max()
    assert err < 1e-6


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_project_matches_opencv(lens):
    cam = CameraModel.looking_at(
        (0.2, -1.0, 2.0), tilt_rad=0.4, focal_px=900, dist_coeffs=LENSES[lens]
    )
    rng = np.random.default_rng(1)
    pts = rng.uniform([-1.5, -0.5, 0.0], [1.5, 2.0, 0.3], size=(200, 3))
    ref, _ = cv2.projectPoints(pts, cam.rvec, cam.tvec, cam.camera_matrix, cam.dist_coeffs)
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-9)


def test_undistort_beats_opencv_default_under_strong_distortion():
    # why the model has its own inverse: OpenCV's default iterations leave visible error
    cam = CameraModel.looking_at((0, 0, 2), focal_px=850, dist_coeffs=LENSES["strong"])
    corner = np.array([[2.0, 2.0]])
    ideal = cam.undistort_pixels(corner)
    opencv = cv2.undistortPoints(
        corner.reshape(-1, 1, 2), cam.camera_matrix, cam.dist_coeffs
    ).reshape(-1, 2)
    ours_px = np.abs(cam.distort_normalised(ideal) - corner).max()
    opencv_px = np.abs(cam.distort_normalised(opencv) - corner).max()
    assert ours_px < 1e-8
    assert opencv_px > 1e-3


@pytest.mark.parametrize(("position", "tilt"), SETUPS)
@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.0])
def test_looking_at_geometry(position, tilt, yaw):
    cam = CameraModel.looking_at(position, tilt_rad=tilt, yaw_rad=yaw, focal_px=800)
    np.testing.assert_allclose(cam.camera_centre_m, position, atol=1e-12)
    # the principal ray meets the floor at the tilt angle, toward the yaw heading
    hit = cam.intersect_plane(np.array([[cam.cx, cam.cy]]))[0]
    reach = position[2] * math.tan(tilt)
    expected = (position[0] + reach * math.cos(yaw), position[1] + reach * math.sin(yaw), 0.0)
    np.testing.assert_allclose(hit, expected, atol=1e-9)
    # image "up" points along the yaw heading on the floor
    up = cam.intersect_plane(np.array([[cam.cx, cam.cy - 50.0]]))[0] - hit
    assert math.cos(math.atan2(up[1], up[0]) - yaw) > 0.999


def test_default_yaw_is_map_view():
    cam = CameraModel.looking_at((0.0, 0.0, 2.0), focal_px=800)
    right, up = cam.project(np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]))
    assert right[0] > cam.cx and abs(right[1] - cam.cy) < 1e-9  # +x to the right
    assert up[1] < cam.cy and abs(up[0] - cam.cx) < 1e-9  # +y to the top


def test_points_behind_and_rays_upward_are_nan():
    cam = CameraModel.looking_at((0.0, 0.0, 2.0), focal_px=800)
    assert np.isnan(cam.project(np.array([[0.0, 0.0, 3.0]]))).all()
    # a plane above the camera cannot be hit by a ray looking down
    assert np.isnan(cam.intersect_plane(np.array([[640.0, 360.0]]), height_m=2.5)).all()


def test_rays_are_unit_and_start_at_centre():
    cam = CameraModel.looking_at((0.1, 0.2, 2.0), tilt_rad=0.3, dist_coeffs=LENSES["mild"])
    origin, dirs = cam.rays_floor(_grid(cam, 8, 5))
    np.testing.assert_allclose(origin, cam.camera_centre_m)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    assert (dirs[:, 2] < 0).all()


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-1.0, 1.0),
    y=st.floats(-0.5, 1.5),
    h=st.floats(0.0, 0.3),
    lens=st.sampled_from(sorted(LENSES)),
)
def test_floor_point_round_trip(x, y, h, lens):
    cam = CameraModel.looking_at((0.0, -0.5, 2.0), tilt_rad=0.3, dist_coeffs=LENSES[lens])
    px = cam.project(np.array([[x, y, h]]))
    back = cam.intersect_plane(px, h)
    np.testing.assert_allclose(back[0], (x, y, h), atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"camera_matrix": np.eye(2)},
        {"camera_matrix": np.diag([-800.0, 800.0, 1.0])},
        {"dist_coeffs": np.zeros(6)},
        {"dist_coeffs": np.array([np.nan, 0, 0, 0, 0])},
        {"image_size": (0, 720)},
        {"rvec": np.zeros(2)},
        {"tvec": np.array([0.0, np.inf, 1.0])},
    ],
)
def test_bad_models_raise_value_error(kwargs):
    base = {
        "camera_matrix": np.array([[800.0, 0, 640], [0, 800, 360], [0, 0, 1]]),
        "dist_coeffs": np.zeros(5),
        "image_size": (1280, 720),
        "rvec": np.zeros(3),
        "tvec": np.array([0.0, 0.0, 2.0]),
    }
    base.update(kwargs)
    with pytest.raises(CameraModelError):
        CameraModel(**base)
    assert issubclass(CameraModelError, ValueError)


def test_model_is_immutable():
    cam = CameraModel.looking_at((0.0, 0.0, 2.0))
    with pytest.raises(ValueError):
        cam.camera_matrix[0, 0] = 1.0


@pytest.mark.parametrize("k1k2", [(-0.12, 0.03), (0.12, 0.03), (0.0, 0.0)])
def test_two_term_radial_shortcut_is_the_full_formula(k1k2):
    """A lens with only k1, k2 takes a shorter path through the distortion; it must give
    the full rational-tangential formula's numbers to the bit, not merely close ones."""
    from wmrtrack.calibration.camera import _distort

    rng = np.random.default_rng(3)
    x, y = rng.normal(0.0, 0.6, (2, 5000))
    d = np.array([*k1k2, 0, 0, 0, 0, 0, 0], float)
    k1, k2 = k1k2
    r2 = x * x + y * y
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * 0.0))
    radial = num / (1.0 + r2 * (0.0 + r2 * (0.0 + r2 * 0.0)))
    xd, yd = _distort(x, y, d)
    assert np.array_equal(xd, x * radial + 2.0 * 0.0 * x * y + 0.0 * (r2 + 2.0 * x * x))
    assert np.array_equal(yd, y * radial + 0.0 * (r2 + 2.0 * y * y) + 2.0 * 0.0 * x * y)
    # and a lens with any other term still takes the full formula (Jacobian too)
    full = _distort(x, y, np.array([*k1k2, 1e-4, 0, 0, 0, 0, 0], float), jacobian=True)
    assert len(full) == 6 and not np.array_equal(full[0], xd)
