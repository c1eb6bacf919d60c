"""Calibration from rendered views recovers the camera the views were rendered with."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.calibration.boards import BoardDetection, CharucoSpec, ChessboardSpec, detect_board
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.floor import floor_extrinsics
from wmrtrack.calibration.intrinsics import calibrate_intrinsics, coverage_of
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, calibration_poses
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

IMAGE_SIZE = (1280, 720)  # the sim camera; at 960x540 a pixel is ~5 mm on a floor 3.5 m away
SETUPS = {
    # name: (camera position [m], tilt [rad], distortion)
    "1.5m-straight-mild": ((0.2, -0.5, 1.5), 0.0, (-0.05, 0.01, 0.0, 0.0, 0.0)),
    "2.2m-15deg-moderate": ((0.0, -1.2, 2.2), math.radians(15), (-0.2, 0.05, 0.001, -0.001, 0.0)),
    "3m-30deg-strong": ((0.3, -1.8, 3.0), math.radians(30), (-0.35, 0.15, 0.0, 0.0, -0.03)),
}
BOARDS = {
    "chessboard": ChessboardSpec(9, 6, 0.025),
    "charuco": CharucoSpec(7, 5, 0.04, 0.03, "DICT_5X5_100"),
}
FLOOR_BOARD = CharucoSpec(8, 6, 0.15, 0.11, "DICT_4X4_50")  # about A0
N_VIEWS = 12


def _camera(setup: str) -> CameraModel:
    position, tilt, dist = SETUPS[setup]
    return CameraModel.looking_at(
        position, tilt_rad=tilt, focal_px=900, image_size=IMAGE_SIZE, dist_coeffs=dist
    )


def _floor_pose(cam: CameraModel) -> BoardPose:
    """The floor board centred on what the camera sees at 65 % of the image height."""
    w, h = cam.image_size
    centre = cam.intersect_plane(np.array([[0.5 * w, 0.65 * h]]))[0]
    x0, y0, x1, y1 = FLOOR_BOARD.extent_m()
    # board x along floor x, board y along floor −y (face up)
    return BoardPose.on_floor(centre[0] - (x1 - x0) / 2, centre[1] + (y1 - y0) / 2)


@pytest.fixture(scope="module", params=sorted(SETUPS))
def setup(request):
    cam = _camera(request.param)
    return request.param, cam, SyntheticScene(cam, None, seed=3)


@pytest.mark.parametrize("board_name", sorted(BOARDS))
def test_intrinsics_and_floor_recover_the_camera(setup, board_name):
    _, cam, scene = setup
    board = BOARDS[board_name]
    detections = [
        detect_board(scene.render_board(board, pose)[0], board)
        for pose in calibration_poses(cam, board, N_VIEWS, seed=1, fill=0.45)
    ]
    found = sum(d is not None for d in detections)
    assert found >= N_VIEWS - 4, f"board found in only {found} of {N_VIEWS} views"
    result = calibrate_intrinsics(detections, cam.image_size)
    k = result.camera_matrix
    for got, want, name in [
        (k[0, 0], cam.fx, "fx"),
        (k[1, 1], cam.fy, "fy"),
        (k[0, 2], cam.cx, "cx"),
        (k[1, 2], cam.cy, "cy"),
    ]:
        assert abs(got / want - 1.0) < 0.005, f"{name} {got:.2f} vs {want:.2f}"
    assert result.rms_px < 0.3

    # the floor board defines the floor frame: compare camera centres in the board's frame
    pose = _floor_pose(cam)
    image, _ = scene.render_board(FLOOR_BOARD, pose)
    detection = detect_board(image, FLOOR_BOARD)
    assert detection is not None
    intrinsics = CameraModel(k, result.dist_coeffs, cam.image_size, np.zeros(3), np.zeros(3))
    floor = floor_extrinsics(intrinsics, detection)
    d = np.diag([1.0, -1.0, -1.0])
    centre_true = d @ pose.rotation.T @ (cam.camera_centre_m - pose.translation_m)
    err_mm = np.linalg.norm(floor.camera.camera_centre_m - centre_true) * 1e3
    assert err_mm < 5.0, f"camera centre off by {err_mm:.1f} mm"
    assert floor.camera_height_m == pytest.approx(cam.camera_centre_m[2], abs=5e-3)


def test_floor_extrinsics_with_exact_intrinsics(setup):
    # isolates the floor step: what a single board view gives when K and distortion are exact
    _, cam, scene = setup
    pose = BoardPose.on_floor()  # the board defines the floor frame
    # move the camera so that it looks at the board at the origin
    hit = cam.intersect_plane(np.array([[cam.cx, 0.65 * cam.height]]))[0]
    x0, y0, x1, y1 = FLOOR_BOARD.extent_m()
    shift = np.array([hit[0] - (x1 - x0) / 2, hit[1] + (y1 - y0) / 2, 0.0])
    moved = cam.with_extrinsics(cam.rvec, cam.tvec + cam.rotation @ shift)
    scene = SyntheticScene(moved, None, seed=3, floor_texture=False)
    image, _ = scene.render_board(FLOOR_BOARD, pose)
    floor = floor_extrinsics(
        moved.with_extrinsics(np.zeros(3), np.zeros(3)), detect_board(image, FLOOR_BOARD)
    )
    assert np.linalg.norm(floor.camera.camera_centre_m - moved.camera_centre_m) < 3e-3
    assert floor.rms_px < 0.2


@pytest.mark.parametrize("n_rows", [1, 2])
def test_floor_extrinsics_needs_corners_spanning_an_area(n_rows):
    # one row of corners leaves the board free to turn about it: refused as a calibration
    # error; a second row (the thinnest strip a board shows) fixes the pose
    cam = _camera("2.2m-15deg-moderate")
    hit = cam.intersect_plane(np.array([[cam.cx, cam.cy]]))[0]
    obj = FLOOR_BOARD.object_points()[: 7 * n_rows]
    origin = np.array([hit[0] - 0.5, hit[1] + 0.2, 0.0])
    pose = BoardPose.on_floor(origin[0], origin[1])  # the board's floor frame is shifted
    px = cam.project(pose.to_floor(obj))
    detection = BoardDetection(px, obj, np.arange(len(obj)))
    intrinsics = cam.with_extrinsics(np.zeros(3), np.zeros(3))
    if n_rows == 1:
        with pytest.raises(CalibrationError, match="on one line"):
            floor_extrinsics(intrinsics, detection)
    else:
        floor = floor_extrinsics(intrinsics, detection)
        got = floor.camera.camera_centre_m
        assert np.linalg.norm(got - (cam.camera_centre_m - origin)) < 1e-6


def test_too_few_views_is_refused():
    cam = _camera("1.5m-straight-mild")
    scene = SyntheticScene(cam, None, seed=0)
    board = BOARDS["charuco"]
    detections = [
        detect_board(scene.render_board(board, p)[0], board)
        for p in calibration_poses(cam, board, 3, seed=2, fill=0.45)
    ]
    with pytest.raises(CalibrationError, match="usable view"):
        calibrate_intrinsics([*detections, None, None], cam.image_size)


@pytest.mark.parametrize(
    ("points", "missing"),
    [
        ([np.array([[10.0, 10.0], [1270.0, 710.0]])], 7),
        ([np.array([[u, v] for u in (100, 640, 1200) for v in (60, 360, 650)], float)], 0),
    ],
)
def test_coverage_names_missing_regions(points, missing):
    cov = coverage_of(points, IMAGE_SIZE)
    assert len(cov.missing) == missing
    if missing:
        assert "centre" in cov.missing and "top-left" not in cov.missing
