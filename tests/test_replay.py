"""Replay: byte-identical logs, --check as a regression test, and recordings cut short by
SIGKILL still replay."""

from __future__ import annotations

import filecmp
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.recording import RecordingReader
from wmrtrack.app.runlog import read_run_log


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("rec")
    rec = base / "run"
    code = main(
        [
            "sim",
            "--seconds",
            "2",
            "--out",
            str(base / "sim"),
            "--record",
            str(rec),
            "--quiet",
            "--no-plots",
        ]
    )
    assert code == 0
    return rec


def test_recording_holds_what_replay_needs(recording: Path) -> None:
    names = {p.name for p in recording.iterdir()}
    assert {
        "frames",
        "frames.csv",
        "log.csv",
        "config.json",
        "calibration.yaml",
        "survey.png",
        "run.json",
        "versions.json",
        "recording.json",
    } <= names
    reader = RecordingReader(recording)
    assert reader.complete and len(reader) == 61  # 2 s at 30 fps, both ends included


def test_replay_twice_gives_byte_identical_logs(recording: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert (
            main(["replay", str(recording), "--out", str(tmp_path / name), "--quiet", "--no-plots"])
            == 0
        )
    assert filecmp.cmp(tmp_path / "a" / "log.csv", tmp_path / "b" / "log.csv", shallow=False)
    assert len(read_run_log(tmp_path / "a" / "log.csv")["t_s"]) > 300


def test_check_passes_unchanged_and_catches_a_changed_gain(recording: Path, tmp_path: Path) -> None:
    same = _cli("replay", str(recording), "--out", str(tmp_path / "same"), "--check", "--no-plots")
    assert same.returncode == 0, same.stderr
    assert "match the recording" in same.stdout
    changed = _cli(
        "replay",
        str(recording),
        "--out",
        str(tmp_path / "k2"),
        "--check",
        "--no-plots",
        "--quiet",
        "--set",
        "gains.k2=500",
    )
    assert changed.returncode == 1
    assert "omega_p_radps" in changed.stderr
    summary = json.loads((tmp_path / "k2" / "summary.json").read_text())
    assert summary["check"]["passed"] is False


def test_a_recording_killed_mid_run_replays_up_to_the_kill(tmp_path: Path) -> None:
    rec = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wmrtrack.app.cli",
            "sim",
            "--seconds",
            "20",
            "--record",
            str(rec),
            "--out",
            str(tmp_path / "sim"),
            "--quiet",
            "--no-plots",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        csv = rec / "frames.csv"
        if csv.exists() and csv.read_text().count("\n") > 15:
            break
        assert proc.poll() is None, "the recording run ended before it could be killed"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    reader = RecordingReader(rec)
    assert not reader.complete
    n = len(reader)
    assert n >= 15
    out = tmp_path / "replayed"
    assert main(["replay", str(rec), "--out", str(out), "--quiet", "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == n and summary["recording_complete"] is False
    recorded = read_run_log(rec / "log.csv")
    assert len(recorded["t_s"]) > 0
    assert recorded["t_s"][-1] >= reader.frame_times().t_capture_s[-1] - 0.1
    # --check compares up to the last frame on disk: past it the replay has no frames where
    # the run had them (it reported a divergence there, exit 1, and never the cut)
    checked = tmp_path / "checked"
    argv = ["replay", str(rec), "--out", str(checked), "--no-plots", "--check"]
    assert main(argv) == 0
    check = json.loads((checked / "summary.json").read_text())["check"]
    assert check["passed"], check["divergences"]
    assert check["compared_until_s"] == reader.rows[-1].t_processed_s


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("missing", "no such folder"),
        ("empty", "not a recording"),
    ],
)
def test_bad_replay_input(tmp_path: Path, target: str, message: str) -> None:
    (tmp_path / "empty").mkdir()
    proc = _cli("replay", str(tmp_path / target), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_bare_video_replays_open_loop(recording: Path, tmp_path: Path) -> None:
    """A video without a log: vision and eq. 23 run on every frame, the robot is assumed
    to follow its command (there is no telemetry)."""
    import cv2

    reader = RecordingReader(recording)
    video = tmp_path / "run.avi"
    writer = None
    for frame in reader.frames():
        if writer is None:
            h, w = frame.image.shape[:2]
            writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h))
        writer.write(frame.image)
    writer.release()
    out = tmp_path / "out"
    code = main(
        [
            "replay",
            str(video),
            "--calib",
            str(recording / "calibration.yaml"),
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(reader)
    cols = read_run_log(out / "log.csv")
    assert len(cols["t_s"]) >= 6 * (len(reader) - 1)  # 200 Hz ticks between 30 Hz frames
    assert abs(cols["e2_m"][-1]) < 0.01  # vision found the robot near the path throughout
    assert _cli("replay", str(video), "--out", str(tmp_path / "x")).returncode == 2  # no --calib
    # what vision saw in the video, against the renderer's truth of the sim that made it
    from wmrtrack.app.sim.scenario import load_scenario
    from wmrtrack.app.vision_log import read_vision_csv

    seen = read_vision_csv(out / "vision.csv")
    truth = read_vision_csv(recording.parent / "sim" / "vision.csv")
    assert len(seen["index"]) == len(reader) and seen["marker_found"].all()
    n = len(seen["index"])
    err = np.hypot(seen["x_m"] - truth["true_x_m"][:n], seen["y_m"] - truth["true_y_m"][:n])
    assert np.median(err) < 0.5e-3 and err.max() < 2e-3  # MJPG-compressed frames
    assert "video_cut_short" not in summary
    # the same video cut in half replays up to the cut, and says it was cut
    half = tmp_path / "half.avi"
    data = video.read_bytes()
    half.write_bytes(data[: len(data) // 2])
    calib = str(recording / "calibration.yaml")
    argv = ["replay", str(half), "--calib", calib, "--out", str(tmp_path / "half-out")]
    proc = _cli(*argv, "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert (
        "half.avi ended after " in proc.stderr and f"its header counts {len(reader)}" in proc.stderr
    )
    cut = json.loads((tmp_path / "half-out" / "summary.json").read_text())
    assert 0 < cut["frames"] < len(reader) and "cut short" in cut["video_cut_short"]
    path = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    d = load_scenario("paper").path.distance_to(path[:, 0], path[:, 1])
    assert np.median(d) < 1e-3 and len(path) > 100


@pytest.mark.parametrize(
    ("fps_in_file", "fps_arg", "expected"), [(15.0, None, 15.0), (15.0, 10, 10.0)]
)
def test_bare_video_replays_on_its_own_frame_rate(
    recording: Path, tmp_path: Path, fps_in_file: float, fps_arg: int | None, expected: float
) -> None:
    """The container's rate (or --fps), not the configured 30 Hz camera rate, sets the
    video's time axis."""
    import cv2

    video = tmp_path / "clip.avi"
    writer = None
    n = 12
    for i, frame in zip(range(n), RecordingReader(recording).frames(), strict=False):
        if writer is None:
            h, w = frame.image.shape[:2]
            writer = cv2.VideoWriter(
                str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps_in_file, (w, h)
            )
        writer.write(frame.image)
        del i
    writer.release()
    out = tmp_path / "out"
    extra = [] if fps_arg is None else ["--fps", str(fps_arg)]
    calib = str(recording / "calibration.yaml")
    argv = ["replay", str(video), "--calib", calib, "--out", str(out), "--quiet", "--no-plots"]
    assert main(argv + extra) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fps"] == pytest.approx(expected)
    t = read_run_log(out / "log.csv")["t_s"]
    # n frames span (n - 1) periods, and the ticks run one more period past the last frame
    assert t[-1] - t[0] == pytest.approx(n / expected, abs=2.0 / 200.0)


def test_fps_is_refused_for_a_recording_folder(recording: Path, tmp_path: Path) -> None:
    proc = _cli("replay", str(recording), "--fps", "15", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "--fps is for a bare video" in proc.stderr


def test_a_14_s_sim_recording_passes_its_own_check(tmp_path: Path) -> None:
    """The simulator waits for the recorder: nothing is dropped, so --check always passes."""
    rec = tmp_path / "rec"
    sim = _cli(
        "sim",
        "--seconds",
        "14",
        "--record",
        str(rec),
        "--out",
        str(tmp_path / "sim"),
        "--quiet",
        "--no-plots",
    )
    assert sim.returncode == 0, sim.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["recording"]["dropped_frames"] == 0
    assert summary["recording"]["frames_written"] == 14 * 30 + 1
    check = _cli("replay", str(rec), "--out", str(tmp_path / "re"), "--check", "--no-plots")
    assert check.returncode == 0, check.stderr
    assert "match the recording" in check.stdout


def test_a_recording_with_dropped_images_still_passes_its_check(
    tmp_path: Path, monkeypatch
) -> None:
    """A live recorder drops images when the disk is slow (it never blocks the loop). Their
    rows keep the pose the loop measured, which replay feeds back at the same moment: the
    check passes, and the drops are in the summary. Forced here with a recorder whose
    encoder is slower than the simulator and which does not wait for it."""
    import time as _time

    import cv2

    from wmrtrack.app import session
    from wmrtrack.app.recording import RecordingWriter

    def slow_live_recorder(folder, cfg, *, simulated_time: bool = False):
        def encode(image):
            _time.sleep(0.02)
            return cv2.imencode(".png", image)[1].tobytes()

        session.check_record_folder(folder)
        rec = RecordingWriter(folder, "png", max_queue=2, encode=encode, block_when_full=False)
        rec.write_json("config", session.config_as_dict(cfg))
        return rec

    monkeypatch.setattr(session, "open_recorder", slow_live_recorder)
    rec = tmp_path / "rec"
    argv = ["sim", "--seconds", "3", "--record", str(rec), "--out", str(tmp_path / "sim")]
    assert main([*argv, "--quiet", "--no-plots"]) == 0
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    dropped = summary["recording"]["dropped_frames"]
    reader = RecordingReader(rec)
    assert dropped > 10 and len(reader.dropped()) == dropped
    assert all(r.pose is not None for r in reader.dropped())
    assert len(reader) + dropped == 3 * 30 + 1
    monkeypatch.undo()
    check = _cli("replay", str(rec), "--out", str(tmp_path / "re"), "--check", "--no-plots")
    assert check.returncode == 0, check.stderr


@pytest.mark.parametrize("image_format", ["jpg", "png"])
def test_a_frame_the_run_refused_is_refused_again_in_a_jpg_replay_only(
    tmp_path: Path, monkeypatch, image_format: str
) -> None:
    """A live run refused one frame that its recorded image would pass (seen under load:
    edge refinement failed on the run's pixels, the jpg detects cleanly). A jpg replay takes
    the run's decision there, says so, and passes --check; a png replay holds the run's own
    pixels, so the same disagreement is a divergence it reports."""
    from wmrtrack.app.perception import FrameResult, Perception

    refused = 40  # mid-line, the robot moving: a pose missing there moves e1
    real_locate = Perception.locate

    def locate(self, frame):
        seen = real_locate(self, frame)
        if frame.index == refused and seen.measurement is not None:
            return FrameResult(seen.detection, None, seen.uncertainty)
        return seen

    monkeypatch.setattr(Perception, "locate", locate)
    rec = tmp_path / "rec"
    argv = ["sim", "--seconds", "3", "--record", str(rec), "--out", str(tmp_path / "sim")]
    argv += ["--set", f"record.image_format={image_format}", "--quiet", "--no-plots"]
    assert main(argv) == 0
    monkeypatch.undo()
    row = next(r for r in RecordingReader(rec).rows if r.index == refused)
    assert row.pose is None and row.file  # recorded as refused, with its image
    check = _cli("replay", str(rec), "--out", str(tmp_path / "re"), "--check", "--no-plots")
    summary = json.loads((tmp_path / "re" / "summary.json").read_text())
    # the pose each tick used (x_m): the run's went on with frame 39's until frame 41; a
    # replay on vision's own answer takes frame 40's, 3 mm further at 0.1 m/s
    old, new = read_run_log(rec / "log.csv"), read_run_log(tmp_path / "re" / "log.csv")
    gap = np.nanmax(np.abs(old["x_m"] - new["x_m"]))
    if image_format == "jpg":
        assert check.returncode == 0, check.stderr
        assert summary["frames_following_the_run"] == [refused]
        assert f"(frames {refused}): the run's decision was followed" in check.stdout
        assert gap < 1e-4  # every tick on the pose the run used, give or take the jpg
    else:
        assert summary["frames_following_the_run"] == []
        assert gap > 1e-3  # vision's own answer on the run's pixels: a real difference
