"""Safety behaviour on wall time against the emulated board over a real pty.

The host side is the real `LiveRunner` + `SerialLink`; the board is `BoardServer` (the
emulated firmware driving the simulated robot) on a pseudo-terminal. Vision is stubbed by a
camera that reports the robot's true pose, so these tests exercise timing and the link, not
image processing (that has its own suites).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from wmrtrack.app.config import load_config
from wmrtrack.app.live import SIGNAL_STOP_BOUND_S, LiveRunner
from wmrtrack.app.loop import PoseMeasurement
from wmrtrack.app.perception import FrameResult
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.path import Line, ReferencePath
from wmrtrack.control.types import Torques
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.protocol import FaultBits
from wmrtrack.drivers.serial_link import SerialLink
from wmrtrack.drivers.sim.board_server import BoardServer
from wmrtrack.drivers.sim.emulated_board import BoardConfig, BoardState
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant

SCENARIO = load_scenario("paper")
CFG = load_config()
# Each test here is about one stop. The board, the torque loop and the camera share this
# process, and with both cores busy (scripts/stress-suite) a starved thread tripped the
# 50 ms telemetry limit or the 3.5-frame camera limit before the stop under test: the limits
# a test is not about are relaxed (each has its own test, here and in test_link_pty.py).
RELAXED = {
    "telemetry": "safety.telemetry_stale_s=0.5",
    "camera": "safety.camera_stall_periods=10.0",
    "command_lag": "safety.command_lag_s=1.0",
}


def cfg_except(*tested: str):
    """The default config with every limit but ``tested`` relaxed."""
    return load_config(None, [v for k, v in RELAXED.items() if k not in tested])


class PoseCamera:
    """Frames at 30 Hz carrying the robot's true pose; can hide the robot or stall."""

    def __init__(self, plant: RobotPlant, fps: float = 30.0, age_s: float = 0.0) -> None:
        self.plant, self.period = plant, 1.0 / fps
        self.age_s = age_s  # each frame is stamped this long before it is delivered
        self.hidden = threading.Event()
        self.stalled = threading.Event()
        self._next = time.monotonic()
        self._index = 0

    def read(self, timeout_s: float | None = None) -> Frame | None:
        if self.stalled.is_set():
            time.sleep(timeout_s or self.period)
            return None
        wait = self._next - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self._next = max(self._next + self.period, time.monotonic() - self.period)
        self._index += 1
        pose = None if self.hidden.is_set() else self.plant.pose
        stamp = time.monotonic() - self.age_s
        return Frame(np.zeros((1, 1), np.uint8), stamp, self._index, truth=pose)

    def close(self) -> None:
        pass


class TruthPerception:
    """Stands in for vision: the frame's true pose is the measurement."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.fail_after = fail_after
        self.calls = 0

    def locate(self, frame: Frame) -> FrameResult:
        self.calls += 1
        if self.fail_after is not None and self.calls > self.fail_after:
            raise RuntimeError("perception crashed")
        if frame.truth is None:
            return FrameResult(None, None)
        return FrameResult(None, PoseMeasurement(frame.truth, frame.t_s))


@pytest.fixture
def rig():
    plant = RobotPlant(PlantConfig(), SCENARIO.start_pose(CFG.robot.point_offset_m))
    # the watchdog relaxed too: a stop must come from the run (_assert_safe checks that)
    server = BoardServer(plant, BoardConfig(watchdog_s=0.5)).start()
    link = SerialLink(server.path).open()
    link.hello()
    yield server, link, plant
    link.close()
    server.stop()


def _wait_disarmed(server: BoardServer, timeout_s: float = 0.5) -> None:
    deadline = time.monotonic() + timeout_s
    while server.board.state is BoardState.ARMED and time.monotonic() < deadline:
        time.sleep(0.005)


def _assert_safe(server: BoardServer, plant: RobotPlant) -> None:
    _wait_disarmed(server)
    assert server.board.state is not BoardState.ARMED
    assert plant.torque == Torques(0.0, 0.0)
    assert not server.board.faults & FaultBits.WATCHDOG  # the run stopped it, not the board


def _run_in_thread(runner: LiveRunner, **kw) -> tuple[threading.Thread, dict]:
    out: dict = {}

    def target() -> None:
        try:
            out["reason"] = runner.run(**kw)
        except BaseException as exc:
            out["error"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, out


def test_tracks_then_stops_when_the_marker_is_lost(rig) -> None:
    server, link, plant = rig
    cam = PoseCamera(plant)
    runner = LiveRunner(cfg_except(), SCENARIO.path, cam, link, TruthPerception())
    th, out = _run_in_thread(runner, max_seconds=10.0)
    time.sleep(1.5)
    assert server.board.state is BoardState.ARMED and plant.state.v_mps > 0.05
    hidden_at = time.monotonic()
    cam.hidden.set()
    th.join(timeout=3.0)
    assert out.get("reason") == "marker_lost"
    stopped_after = time.monotonic() - hidden_at
    assert stopped_after < CFG.safety.marker_timeout_s + 0.3
    _assert_safe(server, plant)
    # showing the marker again does not re-arm: only a new run does
    cam.hidden.clear()
    time.sleep(0.3)
    assert server.board.state is not BoardState.ARMED


def test_camera_stall_stops(rig) -> None:
    server, link, plant = rig
    cam = PoseCamera(plant)
    runner = LiveRunner(cfg_except("camera"), SCENARIO.path, cam, link, TruthPerception())
    th, out = _run_in_thread(runner, max_seconds=10.0)
    time.sleep(1.0)
    cam.stalled.set()
    th.join(timeout=3.0)
    assert out.get("reason") == "camera_stalled"
    _assert_safe(server, plant)


def test_stale_telemetry_stops(rig) -> None:
    server, link, plant = rig
    runner = LiveRunner(
        cfg_except("telemetry"), SCENARIO.path, PoseCamera(plant), link, TruthPerception()
    )
    th, out = _run_in_thread(runner, max_seconds=10.0)
    time.sleep(1.0)
    server.tx_muted = True  # the board's replies stop reaching the host
    th.join(timeout=3.0)
    assert out.get("reason") == "telemetry_stale"
    # the longest gap the run reports is the one that stopped it, not the last one before
    limit = runner.cfg.safety.telemetry_stale_s
    assert runner.stats.max_tick_gap_s >= limit
    server.tx_muted = False
    _assert_safe(server, plant)


def test_exception_disarms(rig) -> None:
    server, link, plant = rig
    runner = LiveRunner(cfg_except(), SCENARIO.path, PoseCamera(plant), link, TruthPerception(20))
    th, out = _run_in_thread(runner, max_seconds=10.0)
    th.join(timeout=5.0)
    assert isinstance(out.get("error"), RuntimeError)
    assert runner.loop.stop_reason == "exception"
    _assert_safe(server, plant)


def test_camera_delivering_old_frames_on_time_stops(rig) -> None:
    """A camera whose every frame arrives on time but was taken 0.35 s earlier (a stuck
    driver queue, a wrong clock): poses keep arriving, so only their age can tell. The
    loop assumes no latency here (camera.latency_s unset), so the limit is
    safety.marker_timeout_s (0.2 s) of age; before, such poses steered the robot (with
    delay compensation up to the odometry horizon, without it for any age)."""
    server, link, plant = rig
    runner = LiveRunner(
        cfg_except(), SCENARIO.path, PoseCamera(plant, age_s=0.35), link, TruthPerception()
    )
    th, out = _run_in_thread(runner, max_seconds=10.0)
    th.join(timeout=5.0)
    assert out.get("reason") == "marker_lost", out
    assert "taken 0.3" in runner.loop.stop_detail
    _assert_safe(server, plant)


def test_exception_in_the_torque_thread_disarms_and_is_raised(rig) -> None:
    """The log's sink runs on the torque thread right after a command went out: a disk
    that fills up there must stop the robot at once and end the run with the error, not
    leave the torque on until the telemetry limit (0.5 s here) calls it a quiet board."""
    server, link, plant = rig
    ticks = []

    def sink(record) -> None:
        ticks.append(record)
        if len(ticks) == 200:
            raise OSError(28, "No space left on device")

    runner = LiveRunner(
        cfg_except(), SCENARIO.path, PoseCamera(plant), link, TruthPerception(), sink=sink
    )
    th, out = _run_in_thread(runner, max_seconds=10.0)
    th.join(timeout=5.0)
    assert isinstance(out.get("error"), OSError), out
    assert runner.loop.stop_reason == "exception"
    _assert_safe(server, plant)


def test_a_stalled_log_write_does_not_hold_up_a_stop(rig) -> None:
    """The tick's record goes to the sink after the torque thread lets go of the loop: a
    log write stalled for 1 s (a slow disk) held the lock before, and a stop asked for
    during it (as a signal asks) reached the board 1 s late."""
    server, link, plant = rig
    stalled = threading.Event()

    def sink(record) -> None:
        if record.phase == "tracking" and not stalled.is_set():
            stalled.set()
            time.sleep(1.0)

    runner = LiveRunner(
        cfg_except(), SCENARIO.path, PoseCamera(plant), link, TruthPerception(), sink=sink
    )
    th, out = _run_in_thread(runner, max_seconds=10.0)
    assert stalled.wait(timeout=5.0)
    runner.request_stop("interrupted")
    t_asked = time.monotonic()
    while server.board.state is BoardState.ARMED and time.monotonic() < t_asked + 3.0:
        time.sleep(0.001)
    stopped_after_s = time.monotonic() - t_asked
    th.join(timeout=5.0)
    assert stopped_after_s <= SIGNAL_STOP_BOUND_S, f"disarmed {stopped_after_s:.3f} s late"
    assert out.get("reason") == "interrupted", out
    _assert_safe(server, plant)


def test_a_signal_during_a_long_call_in_c_stops_at_once(rig) -> None:
    """Python runs a signal's handler on the main thread between bytecodes, so not while
    the main thread is inside one long C call that releases the GIL (OpenCV's functions
    do; hashlib's PBKDF2 stands in here for ~1 s): the stop must not wait for the call to
    end. Runs on the test's main thread, where the runner installs its handlers. The
    camera-stall and marker limits are relaxed beyond the call, so that only the signal
    can stop the run in time (before: camera_stalled, after the call, 0.9 s late)."""
    import hashlib

    server, link, plant = rig
    t0 = time.perf_counter()
    hashlib.pbkdf2_hmac("sha256", b"pw", b"salt", 100_000)
    iterations = max(100_000, round(100_000 * 1.0 / (time.perf_counter() - t0)))
    sent: dict[str, float] = {}

    class SlowPerception(TruthPerception):
        def locate(self, frame: Frame) -> FrameResult:
            if self.calls == 30:

                def interrupt() -> None:
                    time.sleep(0.1)
                    sent["t"] = time.monotonic()
                    os.kill(os.getpid(), signal.SIGINT)

                threading.Thread(target=interrupt, daemon=True).start()
                hashlib.pbkdf2_hmac("sha256", b"pw", b"salt", iterations)
            return super().locate(frame)

    disarmed: dict[str, float] = {}

    def watch() -> None:
        while "t" not in sent or server.board.state is BoardState.ARMED:
            time.sleep(0.001)
        disarmed["t"] = time.monotonic()

    cfg = load_config(
        None,
        [*RELAXED.values(), "safety.camera_stall_periods=60", "safety.marker_timeout_s=3.0"],
    )
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    runner = LiveRunner(cfg, SCENARIO.path, PoseCamera(plant), link, SlowPerception())
    assert threading.current_thread() is threading.main_thread()
    reason = runner.run(max_seconds=10.0)
    watcher.join(timeout=5.0)
    assert reason == "interrupted"
    assert disarmed["t"] - sent["t"] <= SIGNAL_STOP_BOUND_S, disarmed["t"] - sent["t"]
    _assert_safe(server, plant)


def test_path_end_settles_then_disarms(rig) -> None:
    server, link, plant = rig
    start = plant.pose
    short = ReferencePath.from_segments((start.x_m + 0.09, start.y_m + 0.005), 0.0, [Line(0.15)])
    runner = LiveRunner(cfg_except(), short, PoseCamera(plant), link, TruthPerception())
    th, out = _run_in_thread(runner, max_seconds=10.0)
    th.join(timeout=8.0)
    assert out.get("reason") == "path_end"
    assert abs(plant.state.v_mps) < 0.02
    _assert_safe(server, plant)


def _wmrtrack(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "wmrtrack.app.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


@pytest.mark.parametrize(
    ("sig", "code", "reason"),
    [
        (signal.SIGINT, 130, "interrupted"),
        (signal.SIGTERM, 143, "terminated"),
        # a closed terminal or ssh session, and Ctrl-\\: by default each killed the run with
        # the torque on
        (signal.SIGHUP, 129, "hangup"),
        (signal.SIGQUIT, 131, "quit"),
    ],
)
def test_ctrl_c_and_sigterm_disarm_before_exit(
    tmp_path: Path, sig: int, code: int, reason: str
) -> None:
    """`wmrtrack run` in its own process, signalled mid-run, against a board in this one."""
    plant = RobotPlant(PlantConfig(), SCENARIO.start_pose(CFG.robot.point_offset_m))
    sock = str(tmp_path / "pose.sock")
    from wmrtrack.drivers.sim.pose_channel import PosePublisher

    pub = PosePublisher(sock)
    # The promise under test is the signal's. The board's watchdog (0.1 s by default) would
    # disarm it within the bound even if the run ignored the signal, and with both cores busy
    # a starved process can miss the 50 ms telemetry limit or the watchdog before the signal
    # comes (scripts/stress-suite): both have their own tests, so here they are 0.5 s.
    server = BoardServer(
        plant,
        BoardConfig(watchdog_s=0.5),
        on_advance=lambda t, p: pub.publish(t, p.pose, p.twist),
    ).start()
    try:
        proc = _wmrtrack(
            "run",
            "--camera",
            "synthetic",
            "--port",
            server.path,
            "--pose-socket",
            sock,
            "--out",
            str(tmp_path / "out"),
            "--quiet",
            "--set",
            "synthetic.motion_blur=false",
            *("--set", RELAXED["telemetry"], "--set", RELAXED["camera"]),
        )
        deadline = time.monotonic() + 20.0
        while server.board.state is not BoardState.ARMED and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1]
            time.sleep(0.02)
        assert server.board.state is BoardState.ARMED
        time.sleep(0.5)
        proc.send_signal(sig)
        t_signal = time.monotonic()
        # the real-time promise: the robot stops within SIGNAL_STOP_BOUND_S of the signal
        while server.board.state is BoardState.ARMED and time.monotonic() < t_signal + 5.0:
            time.sleep(0.001)
        disarmed_after_s = time.monotonic() - t_signal
        assert disarmed_after_s <= SIGNAL_STOP_BOUND_S, f"disarmed {disarmed_after_s:.3f} s late"
        assert not server.board.faults & FaultBits.WATCHDOG  # the run disarmed it, not the board
        # then the outputs are written (≈ 1.3 s idle, ≈ 2.6 s with both cores busy): the exit
        # is bounded generously, it is no safety promise
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code, err
        _assert_safe(server, plant)
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["stop_reason"] == reason
    finally:
        server.stop()
        pub.close()
        if os.path.exists(sock):
            os.unlink(sock)
