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


# ------------------------------------------------------------------ real floors (issue 12)
def _floor_scene_files(tmp_path, name: str):
    from wmrtrack.drivers.sim.floor_scenes import floor_scene

    scene = floor_scene(name)
    cam = scene.camera
    save_calibration(
        tmp_path / "calib.yaml",
        Calibration(cam.camera_matrix, cam.dist_coeffs, cam.image_size, cam.rvec, cam.tvec),
    )
    cv2.imwrite(str(tmp_path / f"{name}.png"), scene.image)
    return scene, tmp_path / "calib.yaml", tmp_path / f"{name}.png"


def _magenta_near(overlay: np.ndarray, camera, piece_m: np.ndarray) -> float:
    """Share of a true piece's samples with the overlay's colour for them within 3 px."""
    from wmrtrack.app.palette import PATH_OTHERS

    magenta = np.all(overlay == PATH_OTHERS[::-1], axis=2).astype(np.uint8)
    near = cv2.dilate(magenta, np.ones((7, 7), np.uint8))
    px = camera.project(np.column_stack([piece_m, np.zeros(len(piece_m))]))
    u, v = np.round(px[:, 0]).astype(int), np.round(px[:, 1]).astype(int)
    return float(np.mean(near[v, u] > 0))


def test_only_distractors_is_no_path_with_what_was_seen(tmp_path, capsys) -> None:
    scene, calib, image = _floor_scene_files(tmp_path, "only_distractors")
    overlay = tmp_path / "o.png"
    code = main(["detect", "--calib", str(calib), "--overlay", str(overlay), str(image)])
    captured = capsys.readouterr()
    assert code == 3
    out = json.loads(captured.out)
    assert out["robot"] is not None and out["path"] is None
    assert "no path" in captured.err and "Traceback" not in captured.err
    # what was seen: the two strips, their sizes and places
    seen = out["pieces_seen"]
    assert len(seen) == 2
    for piece in seen:
        near = min(
            np.min(np.linalg.norm(t - np.asarray(piece["middle_m"]), axis=1))
            for t in scene.other_tapes_m
        )
        assert near < 0.01 and 0.04 < piece["length_m"] < 0.15
    drawn = cv2.imread(str(overlay))
    assert all(_magenta_near(drawn, scene.camera, t) > 0.8 for t in scene.other_tapes_m)


def test_a_distractor_is_reported_and_ignored(tmp_path, capsys) -> None:
    scene, calib, image = _floor_scene_files(tmp_path, "red_strip")
    overlay = tmp_path / "o.png"
    code = main(["detect", "--calib", str(calib), "--overlay", str(overlay), str(image)])
    captured = capsys.readouterr()
    assert code == 0
    out = json.loads(captured.out)
    assert out["tape"].startswith("dark")  # "auto" found the dark tape, and said so
    assert "auto" in captured.err
    strip = scene.other_tapes_m[0]
    assert any(
        np.min(np.linalg.norm(strip - np.asarray(p["middle_m"]), axis=1)) < 0.01
        for p in out["path_others"]
    )
    assert _magenta_near(cv2.imread(str(overlay)), scene.camera, strip) > 0.8


def test_a_hidden_marker_with_a_start_point_still_finds_the_path(tmp_path, capsys) -> None:
    """The hand covers the marker: --start says where the robot is, its body is masked."""
    scene, calib, image = _floor_scene_files(tmp_path, "hand_over_marker")
    x, y = scene.start_xy_m
    without = main(["detect", "--calib", str(calib), str(image)])
    out0 = json.loads(capsys.readouterr().out)
    code = main(["detect", "--calib", str(calib), "--start", f"{x},{y}", str(image)])
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert without == code == 3  # no marker either way
    assert out["robot"] is None and out["path"] is not None
    pts = np.array(out["path"])
    from path_scoring import distance_to_polyline

    assert np.median(distance_to_polyline(pts, scene.path_m)) < 1e-3
    assert out0["path"] is None or len(out0["path"]) != len(pts)  # the mask made a difference
