"""`wmrtrack calibrate`: the happy path end to end on rendered views, and every bad input."""

from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.commands.calibrate import synthetic_capture_camera
from wmrtrack.calibration.boards import CharucoSpec
from wmrtrack.calibration.calib_file import load_calibration
from wmrtrack.drivers.sim.synthetic_boards import BoardPose
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

CHARUCO = ["--board", "charuco", "--squares-x", "7", "--squares-y", "5"]
CHARUCO += ["--square", "0.04", "--marker", "0.03", "--dict", "DICT_5X5_100"]
FLOOR = ["--board", "charuco", "--squares-x", "8", "--squares-y", "6"]
FLOOR += ["--square", "0.15", "--marker", "0.11", "--dict", "DICT_4X4_50"]
FLOOR_BOARD = CharucoSpec(8, 6, 0.15, 0.11, "DICT_4X4_50")


@pytest.fixture(scope="module")
def views(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("views")
    assert (
        main(
            [
                "calibrate",
                "capture",
                "--camera",
                "synthetic",
                "--out",
                str(out),
                *CHARUCO,
                "--views",
                "10",
            ]
        )
        == 0
    )
    return out


@pytest.fixture(scope="module")
def intrinsics(views, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("calib") / "intrinsics.yaml"
    images = sorted(str(p) for p in views.glob("*.png"))
    assert main(["calibrate", "intrinsics", *CHARUCO, "--out", str(out), *images]) == 0
    return out


def _floor_image(path: Path, board_present: bool = True) -> Path:
    cam = synthetic_capture_camera()
    scene = SyntheticScene(cam, None, seed=5)
    hit = cam.intersect_plane(np.array([[cam.cx, 0.6 * cam.height]]))[0]
    if board_present:
        image, _ = scene.render_board(FLOOR_BOARD, BoardPose.on_floor(hit[0] - 0.6, hit[1] + 0.45))
    else:
        image, _ = scene.render(None)
    cv2.imwrite(str(path), image)
    return path


def test_capture_writes_distinct_views(views):
    assert len(list(views.glob("view_*.png"))) == 10


def test_intrinsics_then_floor_recovers_the_camera(intrinsics, tmp_path, capsys):
    calib = load_calibration(intrinsics)
    truth = synthetic_capture_camera()
    assert calib.camera_matrix[0, 0] == pytest.approx(truth.fx, rel=5e-3)
    assert calib.rms_px is not None and calib.rms_px < 0.3
    out = tmp_path / "camera.yaml"
    image = _floor_image(tmp_path / "floor.png")
    assert (
        main(
            [
                "calibrate",
                "floor",
                "--intrinsics",
                str(intrinsics),
                *FLOOR,
                "--out",
                str(out),
                str(image),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "above the floor" in printed
    assert "1-sigma position on the floor" in printed and "worst corner" in printed
    assert cv2.imread(str(tmp_path / "camera_uncertainty.png")) is not None
    # written through private temporaries (mkstemp: 0600), they get open()'s mode: the
    # calibration was readable by its owner only
    mask = os.umask(0o022)
    os.umask(mask)
    for written in (out, intrinsics, tmp_path / "camera_uncertainty.png"):
        assert stat.S_IMODE(written.stat().st_mode) == 0o666 & ~mask, written
    assert load_calibration(out).calibration_covariance.shape == (15, 15)
    cam = load_calibration(out, expected_image_size=truth.image_size).camera_model()
    assert cam.camera_centre_m[2] == pytest.approx(truth.camera_centre_m[2], abs=5e-3)
    # the board is face up and unrotated, so floor axes agree: the optical axis tilts the same
    axis = cam.rotation[2]
    assert math.degrees(math.acos(-axis[2])) == pytest.approx(math.degrees(0.3), abs=0.2)


def _assert_refused(argv, out: Path, capsys, *needles: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for needle in needles:
        assert needle in err
    assert not out.exists()


def test_unreadable_image_is_refused(views, tmp_path, capsys):
    bad = tmp_path / "broken.png"
    bad.write_text("not an image")
    out = tmp_path / "out.yaml"
    images = [*sorted(str(p) for p in views.glob("*.png")), str(bad)]
    _assert_refused(
        ["calibrate", "intrinsics", *CHARUCO, "--out", str(out), *images],
        out,
        capsys,
        "broken.png",
        "not a readable image",
    )


def test_missing_image_is_refused(tmp_path, capsys):
    out = tmp_path / "out.yaml"
    _assert_refused(
        ["calibrate", "intrinsics", *CHARUCO, "--out", str(out), str(tmp_path / "nope.png")],
        out,
        capsys,
        "nope.png",
    )


def test_mixed_sizes_are_refused(views, tmp_path, capsys):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((480, 640, 3), np.uint8))
    out = tmp_path / "out.yaml"
    images = [*sorted(str(p) for p in views.glob("*.png"))[:3], str(small)]
    _assert_refused(
        ["calibrate", "intrinsics", *CHARUCO, "--out", str(out), *images],
        out,
        capsys,
        "mixed sizes",
        "640x480",
    )


def test_images_without_the_board_are_refused(tmp_path, capsys):
    paths = []
    for i in range(6):
        p = tmp_path / f"empty{i}.png"
        cv2.imwrite(str(p), np.full((720, 1280, 3), 128 + i, np.uint8))
        paths.append(str(p))
    out = tmp_path / "out.yaml"
    _assert_refused(
        ["calibrate", "intrinsics", *CHARUCO, "--out", str(out), *paths], out, capsys, "usable view"
    )


@pytest.mark.parametrize(
    "content",
    ["this is not yaml: [", "%YAML:1.0\n---\nfoo: 1\n", ""],
    ids=["garbage", "other-yaml", "empty"],
)
def test_floor_with_a_file_that_is_not_a_calibration(content, tmp_path, capsys):
    fake = tmp_path / "fake.yaml"
    fake.write_text(content)
    out = tmp_path / "camera.yaml"
    image = _floor_image(tmp_path / "floor.png")
    _assert_refused(
        ["calibrate", "floor", "--intrinsics", str(fake), *FLOOR, "--out", str(out), str(image)],
        out,
        capsys,
        "fake.yaml",
    )


def test_floor_with_mismatched_image_size(intrinsics, tmp_path, capsys):
    image = tmp_path / "small.png"
    cv2.imwrite(str(image), np.zeros((480, 640, 3), np.uint8))
    out = tmp_path / "camera.yaml"
    _assert_refused(
        [
            "calibrate",
            "floor",
            "--intrinsics",
            str(intrinsics),
            *FLOOR,
            "--out",
            str(out),
            str(image),
        ],
        out,
        capsys,
        "image_width/image_height",
    )


def test_floor_without_the_board(intrinsics, tmp_path, capsys):
    image = _floor_image(tmp_path / "empty.png", board_present=False)
    out = tmp_path / "camera.yaml"
    _assert_refused(
        [
            "calibrate",
            "floor",
            "--intrinsics",
            str(intrinsics),
            *FLOOR,
            "--out",
            str(out),
            str(image),
        ],
        out,
        capsys,
        "board not found",
    )


@pytest.mark.parametrize("row", [0, 2, 4])
def test_floor_with_one_row_of_corners_is_refused(intrinsics, tmp_path, capsys, row):
    # only two rows of squares show, so ChArUco finds just the corners between them: a line,
    # about which the board's pose is undetermined (this used to crash in the camera model)
    cam = synthetic_capture_camera()
    scene = SyntheticScene(cam, None, seed=5)
    hit = cam.intersect_plane(np.array([[cam.cx, 0.6 * cam.height]]))[0]
    pose = BoardPose.on_floor(hit[0] - 0.6, hit[1] + 0.45)
    board_image, _ = scene.render_board(FLOOR_BOARD, pose)
    empty, _ = scene.render(None)
    s = FLOOR_BOARD.square_m
    strip = np.array([[0, row * s, 0], [8 * s, row * s, 0], [8 * s, (row + 2) * s, 0]])
    strip = np.vstack([strip, [0, (row + 2) * s, 0]])
    mask = np.zeros(empty.shape[:2], np.uint8)
    cv2.fillPoly(mask, [np.round(cam.project(pose.to_floor(strip))).astype(np.int32)], 255)
    image = tmp_path / "strip.png"
    cv2.imwrite(str(image), np.where(mask[..., None] > 0, board_image, empty))
    out = tmp_path / "camera.yaml"
    _assert_refused(
        [
            "calibrate",
            "floor",
            "--intrinsics",
            str(intrinsics),
            *FLOOR,
            "--out",
            str(out),
            str(image),
        ],
        out,
        capsys,
        "7 corners found lie on one line",
    )


def test_chessboard_without_its_size_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "out.yaml"
    _assert_refused(
        [
            "calibrate",
            "intrinsics",
            "--board",
            "chessboard",
            "--square",
            "0.02",
            "--out",
            str(out),
            "x.png",
        ],
        out,
        capsys,
        "--cols",
    )


def test_capture_goes_on_until_the_grid_is_covered_and_logs_it_to_the_viewer(tmp_path, capsys):
    """--views is a minimum: capture stops when the 4x4 grid of `calibrate intrinsics` is
    complete too, printing it after each view, and --rrd holds each view and its grid."""
    import rerun.chunk as rrc

    out, rrd = tmp_path / "views", tmp_path / "capture.rrd"
    argv = ["calibrate", "capture", "--camera", "synthetic", "--out", str(out), *CHARUCO]
    assert main([*argv, "--views", "3", "--rrd", str(rrd)]) == 0
    printed = capsys.readouterr().out
    saved = sorted(out.glob("view_*.png"))
    assert len(saved) > 3  # three views leave cells empty (the renderer's poses fill 45 %)
    assert "hold no corner" in printed and printed.count("coverage:") == len(saved)
    assert f"coverage complete with {len(saved)} views" in printed
    grids = [ln.strip() for ln in printed.splitlines() if re.fullmatch(r"\s+[#.]{4}", ln)]
    assert len(grids) == 4 * len(saved) and "." not in "".join(grids[-4:])
    rows: dict[str, int] = {}
    for chunk in rrc.RrdReader(rrd).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    for entity in ("/camera/image", "/camera/corners", "/coverage/grid", "/advice"):
        assert rows.get(entity) == len(saved), (entity, rows)
