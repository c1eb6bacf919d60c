"""The real camera class and `wmrtrack run --camera FILE`: a video file standing in for the
camera, against the emulated board on a real pty — the path a new user takes first.

The video is written here: the paper's scene rendered with the robot driving along the tape
at v_r. The robot in the video does not follow the emulator's robot (a video cannot), so
these tests check the plumbing and the timing, not tracking accuracy: the run finds the
marker and the path in the first frame, arms, processes the frames at the file's own rate
and ends disarmed with zero torque.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from emulator_process import start_emulate

from wmrtrack.app.config import load_config
from wmrtrack.app.sim.camera import synthetic_camera_model, synthetic_scene
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.calibration.calib_file import Calibration, save_calibration
from wmrtrack.control.laws import pose_from_tracking_point
from wmrtrack.control.types import Pose, Torques
from wmrtrack.drivers.camera import CameraError, CameraSettings, LiveCamera
from wmrtrack.drivers.protocol import BoardState
from wmrtrack.drivers.sim.board_server import BoardServer
from wmrtrack.drivers.sim.emulated_board import BoardConfig
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant

CFG = load_config()
SCENARIO = load_scenario("paper")
VIDEO_FPS = 15.0  # not the configured 30 Hz: the run must follow the file's own rate
VIDEO_SECONDS = 3.0


def _robot_along_path(t_s: float) -> Pose:
    """The robot with its point P on the tape, s = v_r·t along it, heading the tangent."""
    p = SCENARIO.path.at(min(0.1 * t_s, SCENARIO.path.length_m))
    return pose_from_tracking_point(p.x_m, p.y_m, p.heading_rad, CFG.robot.point_offset_m)


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> tuple[Path, Path]:
    """(video, calibration) of the paper scene; the calibration is the renderer's camera."""
    folder = tmp_path_factory.mktemp("clip")
    camera = synthetic_camera_model(CFG)
    scene = synthetic_scene(CFG, camera, SCENARIO.path.points_m)
    video = folder / "clip.avi"
    w, h = camera.image_size
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), VIDEO_FPS, (w, h))
    assert writer.isOpened()
    for i in range(round(VIDEO_SECONDS * VIDEO_FPS)):
        image, _ = scene.render(_robot_along_path(i / VIDEO_FPS), i / VIDEO_FPS)
        writer.write(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image)
    writer.release()
    calib = folder / "calibration.yaml"
    _save(calib, camera.camera_matrix, camera.image_size)
    return video, calib


def _save(path: Path, matrix: np.ndarray, size: tuple[int, int]) -> None:
    cam = synthetic_camera_model(CFG)
    save_calibration(path, Calibration(matrix, cam.dist_coeffs, size, cam.rvec, cam.tvec))


def test_live_camera_plays_a_file_at_its_own_rate(clip) -> None:
    """The real LiveCamera on a file: every frame, one per file period, then a failure."""
    video, _ = clip
    with LiveCamera(CameraSettings(str(video))) as cam:
        assert cam.paced and cam.fps == pytest.approx(VIDEO_FPS)
        assert cam.warnings == []
        times, sizes = [], set()
        while (frame := cam.read(timeout_s=1.0)) is not None:
            times.append(frame.t_s)
            sizes.add(frame.image.shape[:2])
        assert cam.failure is not None and "end of stream" in cam.failure
    n = round(VIDEO_SECONDS * VIDEO_FPS)
    assert len(times) >= n - 2  # a busy reader may miss one; none is skipped by the grabber
    assert cam.frames_grabbed == n
    assert sizes == {(720, 1280)}
    periods = np.diff(times)
    # paced, not decoded as fast as possible (which takes ~2 ms a frame): the median period
    # is the file's; scheduling on a loaded machine only delays, never hastens, a frame
    assert np.median(periods) == pytest.approx(1.0 / VIDEO_FPS, rel=0.1)
    assert times[-1] - times[0] >= (n - 1) / VIDEO_FPS * 0.98


def test_live_camera_refuses_a_missing_device() -> None:
    with pytest.raises(CameraError, match="cannot open"):
        LiveCamera(CameraSettings("/dev/video97"))


# These tests are about the camera file and the path check: the 50 ms telemetry, 3.5-frame
# camera and 0.2 s marker limits have their own tests (test_safety_pty.py), and a busy
# machine (scripts/stress-suite) must not end these runs by them first
NOT_ABOUT_TIMING = (
    *("--set", "safety.telemetry_stale_s=0.25"),
    *("--set", "safety.command_lag_s=0.5"),
    *("--set", "safety.camera_stall_periods=10"),
    *("--set", "safety.marker_timeout_s=1.0"),
)


def _wmrtrack(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def board():
    start = SCENARIO.start_pose(CFG.robot.point_offset_m)
    # the watchdog relaxed like the run's telemetry limit (NOT_ABOUT_TIMING)
    with BoardServer(RobotPlant(PlantConfig(), start), BoardConfig(watchdog_s=0.5)) as server:
        yield server


def test_run_with_a_video_file_as_the_camera(clip, board, tmp_path) -> None:
    video, calib = clip
    out = tmp_path / "out"
    t0 = time.monotonic()
    res = _wmrtrack(
        "run",
        *("--camera", str(video), "--calib", str(calib), "--port", board.path),
        *("--out", str(out), "--seconds", "2", "--quiet"),
        *NOT_ABOUT_TIMING,
    )
    wall = time.monotonic() - t0
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "duration"
    assert summary["camera"] == str(video)
    timing = summary["timing"]
    # 2 s of a 15 fps file, played in real time: about 30 frames, never the whole file at once
    assert 20 <= timing["frames"] <= 32, timing
    assert timing["frames_no_marker"] == 0
    assert wall >= 2.0
    # the board armed during the run and ended disarmed with zero torque
    assert board.board.state is not BoardState.ARMED
    assert board.board.tau == Torques(0.0, 0.0)
    assert math.isfinite(summary["tau_max_nm"]) and summary["tau_max_nm"] > 0.0
    assert timing["path_checks"] >= 1  # the path was re-checked, and held
    # what vision saw, frame by frame, against the poses the clip was rendered at
    from wmrtrack.app.vision_log import read_vision_csv

    seen = read_vision_csv(out / "vision.csv")
    assert len(seen["index"]) == timing["frames"] and seen["marker_found"].all()
    for k in range(len(seen["index"])):
        true = _robot_along_path(seen["index"][k] / VIDEO_FPS)
        err = math.hypot(seen["x_m"][k] - true.x_m, seen["y_m"][k] - true.y_m)
        assert err < 2e-3, (k, err)  # MJPG frames
    path = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    d = SCENARIO.path.distance_to(path[:, 0], path[:, 1])
    assert np.median(d) < 1e-3 and len(path) > 100


def test_run_with_a_video_file_against_the_emulate_command(clip, tmp_path) -> None:
    """The user's way exactly: `wmrtrack emulate --pty` in one process, `wmrtrack run --camera
    clip.avi` in another; the emulator says how the board ended when it is stopped."""
    video, calib = clip
    # the watchdog relaxed like the run's telemetry limit (NOT_ABOUT_TIMING)
    emu, port = start_emulate("--pty", "--scenario", "paper", "--watchdog-ms", "500")
    try:
        res = _wmrtrack(
            "run",
            *("--camera", str(video), "--calib", str(calib), "--port", port),
            *("--out", str(tmp_path / "out"), "--seconds", "2", "--quiet"),
            *NOT_ABOUT_TIMING,
        )
    finally:
        emu.send_signal(signal.SIGTERM)
        _, emu_err = emu.communicate(timeout=30)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["stop_reason"] == "duration"
    assert summary["timing"]["frames"] >= 20 and summary["timing"]["frames_no_marker"] == 0
    assert summary["tau_max_nm"] > 0.0  # it drove
    assert emu.returncode == 0, emu_err
    assert "emulate: stopped; state DISARMED" in emu_err  # and left the board disarmed


def test_run_with_a_file_of_another_size_than_the_calibration(clip, board, tmp_path) -> None:
    video, _ = clip
    small = tmp_path / "small.yaml"
    k = synthetic_camera_model(CFG).camera_matrix.copy()
    k[:2] *= 0.5
    _save(small, k, (640, 360))
    res = _wmrtrack(
        "run",
        *("--camera", str(video), "--calib", str(small), "--port", board.path),
        *("--out", str(tmp_path / "out"), "--quiet"),
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "1280x720" in res.stderr and "640x360" in res.stderr
    assert board.board.state is not BoardState.ARMED


@pytest.mark.parametrize(
    ("camera", "code", "words"),
    [("7", 4, "cannot open camera"), ("no-such-clip.avi", 2, "no such video file")],
)
def test_run_with_a_camera_that_is_not_there(clip, board, tmp_path, camera, code, words) -> None:
    _, calib = clip
    res = _wmrtrack(
        "run",
        *("--camera", camera, "--calib", str(calib), "--port", board.path),
        *("--out", str(tmp_path / "out"), "--quiet"),
    )
    assert res.returncode == code, res.stderr
    assert res.stderr.count("\n") == 1 and words in res.stderr, res.stderr
    assert board.board.state is not BoardState.ARMED


@pytest.mark.parametrize(
    ("content", "words"),
    [(b"", "not a video OpenCV can decode"), (bytes(range(256)) * 40, "not a video")],
)
def test_run_with_a_file_that_is_not_a_video(clip, board, tmp_path, content, words) -> None:
    """A file is the user's to fix (exit 2, named as a video file, as replay says it); it
    was 'cannot open camera …: no such device' with exit 4, as for a missing camera."""
    _, calib = clip
    video = tmp_path / "clip.avi"
    video.write_bytes(content)
    res = _wmrtrack(
        "run",
        *("--camera", str(video), "--calib", str(calib), "--port", board.path),
        *("--out", str(tmp_path / "out"), "--quiet"),
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and f"video file {video}: {words}" in res.stderr
    assert board.board.state is not BoardState.ARMED
    assert video.read_bytes() == content


@pytest.mark.parametrize(
    ("size", "code", "words"),
    [
        # bad input, exit 2 (as detect says it); it was exit 3, "no usable path"
        ((1, 1), 2, "image is 1x1 but the calibration is for"),
        # no tape seen is no path: the run does not arm (it once drove a phantom 1 m line)
        ((720, 1280), 3, "no tape"),
    ],
    ids=["another-size", "black"],
)
def test_run_refuses_a_survey_it_cannot_use(clip, board, tmp_path, size, code, words) -> None:
    video, calib = clip
    survey = tmp_path / "survey.png"
    cv2.imwrite(str(survey), np.zeros((*size, 3), np.uint8))
    res = _wmrtrack(
        "run",
        *("--camera", str(video), "--calib", str(calib), "--port", board.path),
        *("--survey", str(survey), "--out", str(tmp_path / "out"), "--quiet"),
    )
    assert res.returncode == code, res.stderr
    assert res.stderr.count("\n") == 1 and words in res.stderr
    assert board.board.state is not BoardState.ARMED
    assert board.board.torque_ignored == 0 and board.board.tau == Torques(0.0, 0.0)


def test_run_refuses_a_survey_that_is_not_a_file(clip, board, tmp_path) -> None:
    """A FIFO as --survey would block the image decoder before anything is armed."""
    import os

    video, calib = clip
    fifo = tmp_path / "survey.png"
    os.mkfifo(fifo)
    res = _wmrtrack(
        "run",
        *("--camera", str(video), "--calib", str(calib), "--port", board.path),
        *("--survey", str(fifo), "--out", str(tmp_path / "out"), "--quiet"),
        timeout=30,
    )
    assert res.returncode == 2 and "not a regular file" in res.stderr
    assert board.board.state is not BoardState.ARMED


@pytest.fixture(scope="module")
def clip_tape_pulled(tmp_path_factory) -> tuple[Path, Path]:
    """The same clip, but 1.2 s in the tape is pulled 12 mm sideways (a foot caught it)."""
    folder = tmp_path_factory.mktemp("pulled")
    camera = synthetic_camera_model(CFG)
    scene = synthetic_scene(CFG, camera, SCENARIO.path.points_m)
    pts = SCENARIO.path.points_m
    shifted = synthetic_scene(CFG, camera, pts + np.array([0.0, PULLED_M]))
    video = folder / "pulled.avi"
    w, h = camera.image_size
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), VIDEO_FPS, (w, h))
    for i in range(round(VIDEO_SECONDS * VIDEO_FPS)):
        t = i / VIDEO_FPS
        image, _ = (shifted if t >= PULLED_AT_S else scene).render(_robot_along_path(t), t)
        writer.write(image)
    writer.release()
    calib = folder / "calibration.yaml"
    _save(calib, camera.camera_matrix, camera.image_size)
    return video, calib


PULLED_AT_S = 1.2
PULLED_M = 0.012


def test_a_path_that_moves_stops_the_run(clip_tape_pulled, board, tmp_path) -> None:
    """Re-checked every 0.5 s: the run tracks until the tape moves, then stops with
    path_moved (exit 5) instead of following a path that is no longer there. The unmoved
    clip (test_run_with_a_video_file_as_the_camera) runs its 2 s with the same checks."""
    video, calib = clip_tape_pulled
    out = tmp_path / "out"
    res = _wmrtrack(
        "run",
        *("--camera", str(video), "--calib", str(calib), "--port", board.path),
        *("--out", str(out), "--seconds", "2.8", "--quiet"),
        *("--set", "safety.path_check_period_s=0.5"),
        *NOT_ABOUT_TIMING,
    )
    assert res.returncode == 5, res.stderr
    assert "path_moved" in res.stderr and "mm from the path" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "path_moved"
    assert summary["timing"]["path_checks"] >= 2  # at least one check passed before
    from wmrtrack.app.vision_log import read_vision_csv

    # stopped by the first check after the pull (the file's frame index is its time; the
    # pacing may skip frames on a busy machine): frames up to it, none much past it
    last_frame_t = read_vision_csv(out / "vision.csv")["index"][-1] / VIDEO_FPS
    assert PULLED_AT_S <= last_frame_t <= PULLED_AT_S + 0.5 + 0.3, summary["timing"]
    assert board.board.state is not BoardState.ARMED
    assert board.board.tau == Torques(0.0, 0.0)
