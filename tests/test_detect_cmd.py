"""`wmrtrack detect` end to end on rendered images: JSON, overlay, exit codes."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.calibration.calib_file import Calibration, save_calibration
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.control.path import Arc, Line, ReferencePath
from wmrtrack.control.types import Pose
from wmrtrack.drivers.sim.synthetic_camera import Degradation, SyntheticScene


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("detect")
    cam = CameraModel.looking_at(
        (0.0, -1.0, 2.0),
        tilt_rad=math.radians(26.0),
        dist_coeffs=(-0.3, 0.1, 0, 0, 0),
        focal_px=950.0,
    )
    save_calibration(
        d / "calib.yaml",
        Calibration(cam.camera_matrix, cam.dist_coeffs, cam.image_size, cam.rvec, cam.tvec),
    )
    path = ReferencePath.from_segments((-0.5, -0.2), 0.0, [Line(0.4), Arc(0.3, 1.5), Line(0.2)])
    scene = SyntheticScene(cam, path.points_m, degradation=Degradation(noise_sigma=2, blur_px=0.6))
    p = path.at(0.5)
    pose = Pose(p.x_m, p.y_m, p.heading_rad)
    with_robot, _ = scene.render(pose)
    empty, _ = scene.render(None)
    cv2.imwrite(str(d / "robot.png"), with_robot)
    cv2.imwrite(str(d / "empty.png"), empty)
    cv2.imwrite(str(d / "small.png"), cv2.resize(with_robot, (640, 360)))
    (d / "junk.png").write_bytes(b"not an image")
    return d, pose, path


def test_detect_prints_pose_and_path(scene_files, capsys) -> None:
    d, pose, path = scene_files
    code = main(
        [
            "detect",
            "--calib",
            str(d / "calib.yaml"),
            "--overlay",
            str(d / "o.png"),
            str(d / "robot.png"),
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    r = out["robot"]
    assert math.hypot(r["x_m"] - pose.x_m, r["y_m"] - pose.y_m) < 1e-3
    assert abs(r["heading_rad"] - pose.heading_rad) < math.radians(1.0)
    assert out["marker"]["id"] == 0 and np.shape(out["marker"]["corners_px"]) == (4, 2)
    pts = np.array(out["path"])
    dist = path.distance_to(pts[:, 0], pts[:, 1])
    s = np.arange(len(pts)) * 0.005
    seen = np.ones(len(pts), dtype=bool)
    for a, b in out["path_gaps_m"]:  # the stretch under the robot is interpolated
        seen &= (s < a) | (s > b)
    assert len(out["path_gaps_m"]) == 1
    assert dist[seen].max() < 3e-3 and dist.max() < 0.02
    overlay = cv2.imread(str(d / "o.png"))
    assert overlay is not None and overlay.shape == (720, 1280, 3)


@pytest.mark.parametrize(
    ("image", "extra", "code"),
    [
        ("empty.png", [], 3),  # no marker
        ("small.png", [], 2),  # size does not match the calibration
        ("junk.png", [], 2),  # unreadable
        ("missing.png", [], 2),
        ("robot.png", ["--marker-dict", "DICT_NOPE"], 2),
        ("robot.png", ["--marker-id", "7"], 3),  # another id: not found
    ],
)
def test_detect_bad_input_exit_codes(scene_files, capsys, image, extra, code) -> None:
    d, _, _ = scene_files
    got = main(["detect", "--calib", str(d / "calib.yaml"), *extra, str(d / image)])
    captured = capsys.readouterr()
    assert got == code
    assert "Traceback" not in captured.err and captured.err.strip()
    if code == 3:
        assert json.loads(captured.out)["robot"] is None


def test_detect_bad_calibration(scene_files, capsys, tmp_path) -> None:
    d, _, _ = scene_files
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\nfoo: 1\n")
    assert main(["detect", "--calib", str(bad), str(d / "robot.png")]) == 2
    assert "camera_matrix" in capsys.readouterr().err


@pytest.mark.parametrize("level", [0, 5])
def test_a_black_image_has_no_path(scene_files, capsys, tmp_path, level) -> None:
    """An all-black (or nearly black, noisy) image once gave a phantom 1 m straight path."""
    d, _, _ = scene_files
    rng = np.random.default_rng(level)
    image = rng.integers(0, level + 1, (720, 1280, 3)).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "black.png"), image)
    got = main(["detect", "--calib", str(d / "calib.yaml"), str(tmp_path / "black.png")])
    captured = capsys.readouterr()
    assert got == 3
    out = json.loads(captured.out)
    assert out["robot"] is None and not out["path"]
