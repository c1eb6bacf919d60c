"""Fixed floor markers: `calibrate floor` records them, `calibrate check` checks the camera
against them without the floor board, and `run` refuses to arm when they show that the
camera moved.

Images come from the project's renderer with the markers drawn on its floor; the bumped
cameras are the true one shifted 5 mm or turned 0.2°, as in test_calibration_check.py.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from camera_moves import moved

from wmrtrack.app.cli import main
from wmrtrack.app.config import load_config
from wmrtrack.app.sim.camera import synthetic_camera_model
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.calibration.boards import CharucoSpec, detect_board
from wmrtrack.calibration.calib_file import Calibration, load_calibration, save_calibration
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.check import check_floor_markers
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.floor import floor_extrinsics
from wmrtrack.calibration.floor_markers import FloorMarkers, measure_floor_markers
from wmrtrack.control.laws import pose_from_tracking_point
from wmrtrack.control.types import Pose, Torques
from wmrtrack.drivers.protocol import BoardState
from wmrtrack.drivers.sim.board_server import BoardServer
from wmrtrack.drivers.sim.emulated_board import BoardConfig
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.sim.synthetic_boards import BoardPose
from wmrtrack.drivers.sim.synthetic_camera import Degradation, FloorMarker, SyntheticScene
from wmrtrack.vision.floor_markers import find_floor_markers

DICT = "DICT_4X4_50"  # the robot's marker's (config [marker]); the robot is id 0
# the floor board of test_calibration_check.py; its markers are ids 0..23 of the same
# dictionary, so the fixed markers take ids above them
FLOOR = CharucoSpec(8, 6, 0.15, 0.11, DICT)
FLOOR_ARGS = ["--board", "charuco", "--squares-x", "8", "--squares-y", "6"]
FLOOR_ARGS += ["--square", "0.15", "--marker", "0.11", "--dict", DICT]
TOLERANCE_MM = 2.0
# four markers beside the board, near the image's corners, each turned its own way
MARKERS = tuple(
    FloorMarker(40 + k, xy, 0.08, yaw, DICT)
    for k, (xy, yaw) in enumerate(
        [((-1.1, -0.65), 0.0), ((1.1, -0.65), 0.4), ((-1.2, 0.9), -0.7), ((1.2, 0.9), 1.2)]
    )
)
IDS = tuple(m.marker_id for m in MARKERS)


def _camera() -> CameraModel:
    return CameraModel.looking_at(
        (0.0, -0.6, 2.2),
        tilt_rad=math.radians(15),
        focal_px=900,
        dist_coeffs=(-0.3, 0.1, 0.001, -0.001, 0.0),
    )


def _board_pose() -> BoardPose:
    cam = _camera()
    x0, y0, x1, y1 = FLOOR.extent_m()
    hit = cam.intersect_plane(np.array([[cam.cx, cam.cy]]))[0]
    return BoardPose.on_floor(hit[0] - 0.5 * (x0 + x1), hit[1] + 0.5 * (y0 + y1))


def _save_with_markers(path: Path, camera: CameraModel, markers) -> None:
    """A calibration file of ``camera`` that records the fixed floor ``markers``."""
    save_calibration(path, Calibration.of_camera(camera, floor_markers=markers))


_RENDERS: dict[tuple, np.ndarray] = {}


def _image(cam: CameraModel, seed: int, board: bool = False, markers: bool = True) -> np.ndarray:
    """The floor seen by ``cam`` (rendered once, blurred as the "mild" level) with the fixed
    markers and, with ``board``, the floor board where it lay at calibration; an independent
    draw of the sensor noise (2 grey levels) each time."""
    key = (cam.rvec.tobytes(), cam.tvec.tobytes(), board, markers)
    if key not in _RENDERS:
        scene = SyntheticScene(
            cam,
            None,
            degradation=Degradation(blur_px=0.6),
            floor_markers=MARKERS if markers else (),
        )
        img = scene.render_board(FLOOR, _board_pose())[0] if board else scene.render(None)[0]
        _RENDERS[key] = img.astype(np.float64)
    noise = np.random.default_rng(seed).normal(0.0, 2.0, _RENDERS[key].shape)
    return np.clip(_RENDERS[key] + noise, 0, 255).astype(np.uint8)


def _save_intrinsics(path: Path) -> None:
    cam = _camera()
    save_calibration(path, Calibration(cam.camera_matrix, cam.dist_coeffs, cam.image_size))


# ------------------------------------------------------------------ calibrate floor


def test_calibrate_floor_records_the_markers(tmp_path, capsys) -> None:
    """Every fixed marker in the floor image, at its true place to the calibration's
    accuracy; not the board's markers (same dictionary), not the robot's id."""
    intr, out, image = tmp_path / "intr.yaml", tmp_path / "calib.yaml", tmp_path / "floor.png"
    _save_intrinsics(intr)
    cv2.imwrite(str(image), _image(_camera(), 100, board=True))
    argv = ["calibrate", "floor", *FLOOR_ARGS, "--intrinsics", str(intr), "--out", str(out)]
    assert main([*argv, str(image)]) == 0
    assert "floor markers recorded: 40, 41, 42, 43" in capsys.readouterr().out
    markers = load_calibration(out).floor_markers
    assert markers is not None and markers.ids == IDS and markers.dictionary == DICT
    # the calibration's floor frame is the board's: the scene's shifted by the board pose
    shift = _board_pose().translation_m[:2]
    err = [
        np.linalg.norm(markers.corners_of(m.marker_id)[:, :2] - (m.corners_floor()[:, :2] - shift))
        for m in MARKERS
    ]
    print(f"\n[floor markers recorded] largest corner error {1e3 * max(err):.2f} mm")
    assert max(err) < 2e-3

    # asked for by id: exactly those; one not in view, the board's or the robot's: refused
    assert main([*argv, "--floor-markers", "41,43", str(image)]) == 0
    assert load_calibration(out).floor_markers.ids == (41, 43)
    assert main([*argv, "--floor-markers", "none", str(image)]) == 0
    assert load_calibration(out).floor_markers is None
    capsys.readouterr()
    for ids, words in (("41,47", "47 not found"), ("5,40", "board's"), ("0", "robot's")):
        assert main([*argv, "--floor-markers", ids, str(image)]) == 2
        err_text = capsys.readouterr().err
        assert err_text.count("\n") == 1 and words in err_text, err_text
    assert load_calibration(out).floor_markers is None  # nothing written by a refusal


def test_calibrate_floor_without_markers_in_view(tmp_path, capsys) -> None:
    intr, out, image = tmp_path / "intr.yaml", tmp_path / "calib.yaml", tmp_path / "floor.png"
    _save_intrinsics(intr)
    cv2.imwrite(str(image), _image(_camera(), 100, board=True, markers=False))
    argv = ["calibrate", "floor", *FLOOR_ARGS, "--intrinsics", str(intr), "--out", str(out)]
    assert main([*argv, str(image)]) == 0
    assert "no fixed floor markers in view" in capsys.readouterr().out
    assert load_calibration(out).floor_markers is None


# ------------------------------------------------------------------ the check itself


@pytest.fixture(scope="module")
def calibrated() -> tuple[CameraModel, FloorMarkers]:
    """What `calibrate floor` makes of the board-and-markers image: the floor pose from
    the board, the markers measured through it."""
    cam = _camera()
    image = _image(cam, seed=100, board=True)
    model = floor_extrinsics(
        cam.with_extrinsics(np.zeros(3), np.zeros(3)), detect_board(image, FLOOR)
    ).camera
    seen = find_floor_markers(image, model, DICT, exclude={0, *range(24)})
    return model, measure_floor_markers(model, DICT, seen.corners_px)


def _check(calibrated, cam: CameraModel, seed: int):
    model, markers = calibrated
    seen = find_floor_markers(_image(cam, seed), model, DICT, markers.ids)
    assert set(seen.corners_px) == set(IDS)
    return check_floor_markers(model, seen.corners_px, markers, TOLERANCE_MM)


def test_unmoved_camera_passes_20_noise_draws(calibrated) -> None:
    results = [_check(calibrated, _camera(), seed) for seed in range(20)]
    print(
        f"\n[floor markers unmoved] worst floor RMS {max(r.floor_rms_mm for r in results):.3f}"
        f" mm, worst reprojection {max(r.reprojection_rms_px for r in results):.3f} px "
        f"(tolerance {results[0].tolerance_px:.3f} px)"
    )
    assert not any(r.moved for r in results)
    assert all(r.n_corners == 16 and len(r.per_marker_mm) == 4 for r in results)


BUMPS = {
    "shift x 5 mm": {"shift_m": (0.005, 0.0, 0.0)},
    "shift y 5 mm": {"shift_m": (0.0, 0.005, 0.0)},
    "shift -x -y 5 mm": {"shift_m": (-0.0035, -0.0035, 0.0)},
    "shift z 5 mm (up)": {"shift_m": (0.0, 0.0, 0.005)},
    "tilt 0.2 deg about image x": {"turn_rad": (math.radians(0.2), 0.0, 0.0)},
    "tilt 0.2 deg about image y": {"turn_rad": (0.0, math.radians(0.2), 0.0)},
    "turn 0.2 deg about the optical axis": {"turn_rad": (0.0, 0.0, math.radians(0.2))},
}


@pytest.mark.parametrize("bump", list(BUMPS))
def test_moved_camera_is_flagged(calibrated, bump) -> None:
    r = _check(calibrated, moved(_camera(), **BUMPS[bump]), seed=1)
    print(
        f"\n[floor markers {bump}] floor RMS {r.floor_rms_mm:.2f} mm, "
        f"{r.reprojection_rms_px:.3f} px"
    )
    assert r.moved


def test_check_needs_a_recorded_marker_in_view(calibrated) -> None:
    model, markers = calibrated
    with pytest.raises(ValueError, match="none of the recorded floor markers"):
        check_floor_markers(model, {7: np.zeros((4, 2))}, markers, TOLERANCE_MM)


def test_a_marker_knocked_out_of_place_shows_as_one(calibrated) -> None:
    """A moved marker fails the check too (it no longer is where it was recorded), and the
    per-marker figures say which one it is, where a moved camera moves them all."""
    model, markers = calibrated
    seen = find_floor_markers(_image(_camera(), 5), model, DICT, markers.ids).corners_px
    knocked = {**seen, 42: seen[42] + np.array([4.0, 0.0])}  # ~10 mm on the floor
    r = check_floor_markers(model, knocked, markers, TOLERANCE_MM)
    per = dict(r.per_marker_mm)
    assert r.moved and per[42] > 5.0 and max(per[i] for i in (40, 41, 43)) < 0.5


# ------------------------------------------------------------------ calibrate check


@pytest.fixture
def calib_file(calibrated, tmp_path) -> Path:
    model, markers = calibrated
    path = tmp_path / "camera.yaml"
    _save_with_markers(path, model, markers)
    return path


def test_check_command_uses_the_markers(calib_file, tmp_path, capsys) -> None:
    cam = _camera()
    still, bumped = tmp_path / "still.png", tmp_path / "bumped.png"
    bare, board = tmp_path / "bare.png", tmp_path / "board.png"
    cv2.imwrite(str(still), _image(cam, 3))
    cv2.imwrite(str(bumped), _image(moved(cam, shift_m=(0.005, 0, 0)), 3))
    cv2.imwrite(str(bare), _image(cam, 3, markers=False))
    cv2.imwrite(str(board), _image(cam, 3, board=True, markers=False))
    argv = ["calibrate", "check", "--calib", str(calib_file)]
    # no --board needed when the markers are in view
    assert main([*argv, str(still)]) == 0
    out = capsys.readouterr().out
    assert "floor markers 40, 41, 42, 43, 16 corners" in out and "calibration holds" in out
    assert main([*argv, str(bumped)]) == 1
    out = capsys.readouterr().out
    assert "has moved" in out and "marker 41:" in out
    # no marker in view: the board if given (saying so), else a one-line refusal
    assert main([*argv, *FLOOR_ARGS, str(board)]) == 0
    out = capsys.readouterr().out
    assert "checking the floor board instead" in out and "floor board, " in out
    assert main([*argv, str(bare)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no recorded floor marker in view" in err


# ------------------------------------------------------------------ the calibration file


def test_file_round_trip_and_old_files(calibrated, tmp_path) -> None:
    model, markers = calibrated
    base = Calibration(
        model.camera_matrix, model.dist_coeffs, model.image_size, model.rvec, model.tvec
    )
    old = tmp_path / "old.yaml"
    save_calibration(old, base)
    assert "floor_markers" not in old.read_text()  # what files before this change hold
    assert load_calibration(old).floor_markers is None
    new = tmp_path / "new.yaml"
    save_calibration(new, dataclasses.replace(base, floor_markers=markers))
    back = load_calibration(new).floor_markers
    assert back.ids == markers.ids and back.dictionary == DICT
    np.testing.assert_array_equal(back.corners_m, markers.corners_m)
    # the example run's calibration (written before floor markers existed) still loads
    example = Path(__file__).parents[1] / "data" / "example-run" / "calibration.yaml"
    assert load_calibration(example).floor_markers is None


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda t: t.replace("floor_markers_dictionary: DICT_4X4_50", ""), "dictionary: missing"),
        (lambda t: t.replace("DICT_4X4_50", "DICT_NOPE"), "unknown ArUco dictionary"),
        (lambda t: t.replace("data: [ 40.,", "data: [ 40.5,"), "integers"),
        (lambda t: t.replace("data: [ 40.,", "data: [ 99.,"), "not in"),
        (lambda t: t.replace("data: [ 40.,", "data: [ 41.,"), "twice"),
    ],
    ids=["no-dictionary", "bad-dictionary", "fractional-id", "id-out-of-range", "duplicate-id"],
)
def test_malformed_floor_markers_are_refused(calibrated, tmp_path, edit, words) -> None:
    model, markers = calibrated
    path = tmp_path / "c.yaml"
    _save_with_markers(path, model, markers)
    text = path.read_text()
    edited = edit(text)
    assert edited != text
    path.write_text(edited)
    with pytest.raises(CalibrationError, match=words) as info:
        load_calibration(path)
    assert "floor_markers" in str(info.value)


# ------------------------------------------------------------------ run --camera FILE

CFG = load_config()
SCENARIO = load_scenario("paper")
VIDEO_FPS = 15.0
VIDEO_SECONDS = 2.5  # the run drives 1 s of it: the rest is room for a slow start
# beside the paper path, inside the synthetic camera's view (x -0.5..1.8, y 0..1.4 m)
RUN_MARKERS = tuple(
    FloorMarker(40 + k, xy, 0.08, 0.3 * k, DICT)
    for k, xy in enumerate([(-0.2, 0.25), (1.5, 0.25), (-0.2, 1.15), (1.5, 1.15)])
)
# these runs are about the decision to arm: the timing limits have their own tests
# (test_safety_pty.py), and a busy machine must not end these runs by them first. Wider
# than test_run_camera_file.py's 0.25 s: with the suite beside them on two cores a run
# here once went 250 ms without telemetry
NOT_ABOUT_TIMING = (
    *("--set", "safety.telemetry_stale_s=1.0"),
    *("--set", "safety.command_lag_s=1.0"),
    *("--set", "safety.camera_stall_periods=10"),
    *("--set", "safety.marker_timeout_s=1.0"),
)


def _robot_along_path(t_s: float) -> Pose:
    p = SCENARIO.path.at(min(0.1 * t_s, SCENARIO.path.length_m))
    return pose_from_tracking_point(p.x_m, p.y_m, p.heading_rad, CFG.robot.point_offset_m)


def _run_scene(camera: CameraModel, markers: bool) -> SyntheticScene:
    s = CFG.synthetic
    return SyntheticScene(
        camera,
        SCENARIO.path.points_m,
        marker=CFG.marker,
        degradation=Degradation(noise_sigma=s.noise_sigma, blur_px=s.blur_px),
        seed=CFG.sim.seed,
        floor_markers=RUN_MARKERS if markers else (),
    )


def _clip(path: Path, scene: SyntheticScene) -> Path:
    w, h = scene.camera.image_size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), VIDEO_FPS, (w, h))
    assert writer.isOpened()
    for i in range(round(VIDEO_SECONDS * VIDEO_FPS)):
        writer.write(scene.render(_robot_along_path(i / VIDEO_FPS), i / VIDEO_FPS)[0])
    writer.release()
    return path


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict[str, Path]:
    """Clips of the paper scene (unmoved, camera turned 0.2°, no floor markers) and the
    calibration: the renderer's camera, the markers measured in an unmoved frame."""
    folder = tmp_path_factory.mktemp("floor-marker-clips")
    camera = synthetic_camera_model(CFG)
    scene = _run_scene(camera, True)
    seen = find_floor_markers(scene.render(None, 0.0)[0], camera, DICT, exclude={0})
    markers = measure_floor_markers(camera, DICT, seen.corners_px)
    assert markers is not None and markers.ids == tuple(m.marker_id for m in RUN_MARKERS)
    calib = folder / "calibration.yaml"
    _save_with_markers(calib, camera, markers)
    turned = moved(camera, turn_rad=(math.radians(0.2), 0.0, 0.0))
    return {
        "calib": calib,
        "still": _clip(folder / "still.avi", scene),
        "turned": _clip(folder / "turned.avi", _run_scene(turned, True)),
        "bare": _clip(folder / "bare.avi", _run_scene(camera, False)),
    }


@pytest.fixture
def board():
    start = SCENARIO.start_pose(CFG.robot.point_offset_m)
    # the watchdog relaxed beyond the run's telemetry limit (NOT_ABOUT_TIMING)
    with BoardServer(RobotPlant(PlantConfig(), start), BoardConfig(watchdog_s=1.5)) as server:
        yield server


def _run(clip: Path, calib: Path, port: str, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            *(sys.executable, "-m", "wmrtrack.app.cli", "run"),
            *("--camera", str(clip), "--calib", str(calib), "--port", port),
            *("--out", str(out), "--seconds", "1", *NOT_ABOUT_TIMING),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_run_refuses_to_arm_when_the_cameramoved(clips, board, tmp_path) -> None:
    res = _run(clips["turned"], clips["calib"], board.path, tmp_path / "out")
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1, res.stderr
    assert "the camera has moved" in res.stderr and "not arming" in res.stderr
    assert "floor markers 40, 41, 42, 43" in res.stderr
    # the board was never armed and saw no torque
    assert board.board.arms == 0 and board.board.torques_applied == 0
    assert board.board.torque_ignored == 0 and board.board.tau == Torques(0.0, 0.0)
    assert board.board.state is not BoardState.ARMED


def test_run_arms_when_the_camera_is_where_it_was(clips, board, tmp_path) -> None:
    res = _run(clips["still"], clips["calib"], board.path, tmp_path / "out")
    assert res.returncode == 0, res.stderr
    assert "floor markers 40, 41, 42, 43: camera unmoved" in res.stderr
    assert board.board.arms >= 1 and board.board.torques_applied > 0
    assert board.board.state is not BoardState.ARMED  # and disarmed at the end


def test_run_goes_on_when_no_marker_is_in_view(clips, board, tmp_path) -> None:
    """Recorded but none in view (covered, or taken up): said on stderr, and the run goes
    on, the path and the robot's marker having been found."""
    res = _run(clips["bare"], clips["calib"], board.path, tmp_path / "out")
    assert res.returncode == 0, res.stderr
    assert "none of the floor markers 40, 41, 42, 43" in res.stderr
    assert "the camera is not checked" in res.stderr
    assert board.board.arms >= 1
