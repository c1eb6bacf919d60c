"""The marker suite end to end: the camera comes from `wmrtrack calibrate`, not from the truth.

For each setup of test_vision_synthetic, chessboard views rendered through the true lens go
through `wmrtrack calibrate intrinsics`, one ChArUco board rendered flat on the floor through
`wmrtrack calibrate floor`, and the marker detector runs on the calibration file's camera
while the frames are still rendered through the true one. The calibration's floor frame is
the floor board's, so detections are moved into the scene's frame by the board's (known)
placement before they are compared with the truth.

Measured (mild images, 12 views at 45 % fill): marker position error mean 0.2–0.4 mm,
max 0.5–1.3 mm; heading mean ≤ 0.1°, max 0.31° (with the true camera: mean 0.05–0.1 mm).
With the views at 35 % fill the border of the 2.2 m lens is poorly covered: max 5.5 mm.
The bounds below are the issue's clean/mild bounds loosened by the calibration's share
(mean 1 mm, max 3 mm); the test prints the figures.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.calibration.boards import BOARD_TO_FLOOR_ON_FLOOR, CharucoSpec, ChessboardSpec
from wmrtrack.calibration.calib_file import load_calibration
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import wrap_angle
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, calibration_poses
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene
from wmrtrack.drivers.sim.synthetic_setups import LEVELS, SETUPS, make_camera, poses_over_view
from wmrtrack.vision.marker import MarkerDetector

CHESS = ChessboardSpec(9, 6, 0.03)
CHESS_ARGS = ["--board", "chessboard", "--cols", "9", "--rows", "6", "--square", "0.03"]
FLOOR = CharucoSpec(8, 6, 0.15, 0.11, "DICT_4X4_50")
FLOOR_ARGS = ["--board", "charuco", "--squares-x", "8", "--squares-y", "6"]
FLOOR_ARGS += ["--square", "0.15", "--marker", "0.11", "--dict", "DICT_4X4_50"]


def floor_board_pose(camera: CameraModel) -> BoardPose:
    """The floor board centred under the image centre, unrotated."""
    x0, y0, x1, y1 = FLOOR.extent_m()
    hit = camera.intersect_plane(np.array([[camera.cx, camera.cy]]))[0]
    # face up the board's y runs along the floor's −y (BOARD_TO_FLOOR_ON_FLOOR)
    return BoardPose.on_floor(hit[0] - 0.5 * (x0 + x1), hit[1] + 0.5 * (y0 + y1))


def calibrate_by_commands(camera: CameraModel, folder: Path) -> tuple[CameraModel, BoardPose]:
    """The camera as `wmrtrack calibrate intrinsics` + `floor` estimate it from renders."""
    scene = SyntheticScene(camera, None, degradation=LEVELS["mild"], seed=9)
    views = []
    for i, pose in enumerate(calibration_poses(camera, CHESS, 12, seed=1, fill=0.45)):
        image, _ = scene.render_board(CHESS, pose, t_s=float(i))
        views.append(folder / f"view_{i:02d}.png")
        cv2.imwrite(str(views[-1]), image)
    intrinsics = folder / "intrinsics.yaml"
    argv = ["calibrate", "intrinsics", *CHESS_ARGS, "--out", str(intrinsics)]
    assert main([*argv, *map(str, views)]) == 0
    board_pose = floor_board_pose(camera)
    image, _ = scene.render_board(FLOOR, board_pose, t_s=100.0)
    cv2.imwrite(str(folder / "floor.png"), image)
    out = folder / "camera.yaml"
    argv = ["calibrate", "floor", "--intrinsics", str(intrinsics), *FLOOR_ARGS, "--out", str(out)]
    assert main([*argv, str(folder / "floor.png")]) == 0
    calib = load_calibration(out, expected_image_size=camera.image_size)
    return calib.camera_model(), board_pose


@pytest.mark.parametrize("setup", list(SETUPS))
def test_marker_pose_with_a_calibrated_camera(setup: str, tmp_path: Path, capsys) -> None:
    truth_cam = make_camera(setup)
    estimated, board_pose = calibrate_by_commands(truth_cam, tmp_path)
    # calibration floor frame → scene floor frame: a turn about z and a shift
    to_scene = board_pose.rotation @ BOARD_TO_FLOOR_ON_FLOOR
    yaw = math.atan2(to_scene[1, 0], to_scene[0, 0])
    scene = SyntheticScene(truth_cam, None, marker=MarkerSpec(), degradation=LEVELS["mild"])
    detector = MarkerDetector(estimated)
    pos, head, visible = [], [], 0
    for i, pose in enumerate(poses_over_view(truth_cam, 12, seed=0)):
        image, truth = scene.render(pose, t_s=i / 30.0)
        if not truth.marker_visible:
            continue
        visible += 1
        det = detector.detect(image, t_s=i / 30.0)
        assert det is not None, f"marker missed at {pose}"
        xy = to_scene @ np.array([det.pose.x_m, det.pose.y_m, 0.0]) + board_pose.translation_m
        pos.append(math.hypot(xy[0] - pose.x_m, xy[1] - pose.y_m))
        head.append(abs(wrap_angle(det.pose.heading_rad + yaw - pose.heading_rad)))
    pos_mm, head_deg = 1e3 * np.array(pos), np.degrees(head)
    with capsys.disabled():
        print(
            f"\n[calibrated {setup} mild] {visible} frames: pos mean {pos_mm.mean():.2f} max "
            f"{pos_mm.max():.2f} mm, heading mean {head_deg.mean():.3f} max "
            f"{head_deg.max():.3f} deg; camera height {estimated.camera_centre_m[2]:.4f} m "
            f"(true {truth_cam.camera_centre_m[2]:.4f})"
        )
    assert visible >= 8
    assert pos_mm.mean() <= 1.0 and pos_mm.max() <= 3.0, pos_mm
    assert head_deg.mean() <= 0.3 and head_deg.max() <= 1.0, head_deg
