"""A board that lies, on a real pty, against the real `wmrtrack run` (and `link-check`).

``LyingBoard`` speaks the real codec (drivers/protocol.py) and behaves like the firmware
in everything but the one lie it is told to tell: NaN, infinite or absurd wheel speeds
while armed, a clock that steps backwards or leaps ahead, another protocol version in
HELLO_ACK, a state byte no firmware defines, or no telemetry at all. `wmrtrack run
--camera synthetic` runs in its own process (its timing is then independent of this
one's); the robot it sees stands still at the start of the paper path (a fixed pose
published on the pose socket). Each test asserts the exit code, the summary's stop reason
and what the board received last: it must end disarmed with zero torque, or never have
been armed.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import select
import subprocess
import sys
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.types import Twist
from wmrtrack.drivers.protocol import (
    PROTOCOL_VERSION,
    Ack,
    Arm,
    BoardState,
    ClearFault,
    Disarm,
    FrameDecoder,
    Hello,
    HelloAck,
    Message,
    ProtocolError,
    TelemetryMsg,
    Torque,
    decode_message,
    encode_frame,
)
from wmrtrack.drivers.sim.pose_channel import PosePublisher

TELEMETRY_PERIOD_S = 0.005  # [s] 200 Hz, as the firmware
LIE_AFTER_ARMED_S = 0.3  # [s] honest this long after ARM (the run drives), then the lie
LATE_S = 0.3  # [s] "late": how long the board then holds each frame before acting on it
US_WRAP = 1 << 32


@dataclass
class Received:
    """What the board was told, in order, as far as safety goes."""

    arms: int = 0
    disarms_after_last_arm: int = 0
    torques: int = 0
    last_torque: tuple[float, float] | None = None
    nonzero_torques: int = 0
    nonzero_torques_while_lying: int = 0  # sent before the host heard the lie: in flight


class LyingBoard:
    """The board side of the link on a pty; ``lie`` picks how it lies (see module doc).

    Lies: "nan", "inf", "huge" (1e30 rad/s) wheel speeds, "time_back" (its clock jumps 1 s
    back) and "time_jump" (2000 s ahead) once armed for LIE_AFTER_ARMED_S; "version"
    (HELLO_ACK says protocol 2); "header_version" (every frame's header says protocol 2);
    "bad_state" (every TELEMETRY carries state 7); "silent" (answers HELLO, never sends
    telemetry); "wrap" (no lie: quiet until armed, its µs clock starting 0.5 s before it
    wraps, so that the wrap falls in the run however long the run takes to arm); "late"
    (once armed for LIE_AFTER_ARMED_S, acts on every host frame LATE_S after it arrived, as
    a link that buffers, while its telemetry keeps coming on time)."""

    def __init__(self, lie: str) -> None:
        self.lie = lie
        self.rx = Received()
        self.armed = False
        self.wrapped_while_armed = False
        self._start_us = US_WRAP - 500_000 if lie == "wrap" else 0
        self._last_us: int | None = None
        self._decoder = FrameDecoder()
        self._tx_seq = 0
        self._last_seq = 0
        self._session = False
        self._armed_at: float | None = None
        self._time_offset_us = 0
        self._stop = threading.Event()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # binary frames: no echo, no line discipline
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._t0: float | None = None  # the clock starts with the first telemetry
        self._held: list[tuple[float, object]] = []  # "late": (arrival, frame) not acted on
        self._thread = threading.Thread(target=self._serve, name="lying-board", daemon=True)

    def __enter__(self) -> LyingBoard:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    # ------------------------------------------------------------------ the board thread

    def _serve(self) -> None:
        next_tel = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            wait = max(0.0, next_tel - now)
            if self._held:  # wake for the next held frame too
                wait = min(wait, max(0.0, self._held[0][0] + LATE_S - now))
            ready, _, _ = select.select([self._master], [], [], wait)
            if ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    data = b""
                for frame in self._decoder.feed(data):
                    if self.lie == "late" and self._lying_now(time.monotonic()):
                        self._held.append((time.monotonic(), frame))
                    else:
                        self._act_on(frame)
            while self._held and time.monotonic() - self._held[0][0] >= LATE_S:
                self._act_on(self._held.pop(0)[1])
            now = time.monotonic()
            if now >= next_tel:
                quiet = self.lie == "silent" or (self.lie == "wrap" and not self.armed)
                if self._session and not quiet:
                    self._send(self._telemetry(now))
                # a fixed schedule that skips ahead instead of bursting, as the firmware's
                next_tel += TELEMETRY_PERIOD_S * max(
                    1, math.ceil((now - next_tel) / TELEMETRY_PERIOD_S)
                )

    def _act_on(self, frame) -> None:
        self._last_seq = frame.seq
        self._session = True
        try:
            self._on_message(decode_message(frame), frame.seq)
        except ProtocolError:
            pass

    def _on_message(self, msg: Message, seq: int) -> None:
        rx = self.rx
        if isinstance(msg, Hello):
            version = PROTOCOL_VERSION + 1 if self.lie == "version" else PROTOCOL_VERSION
            self.armed = False  # HELLO disarms, as on the real board
            self._send(HelloAck(version, 0, 1, 0, 0x4C494152))
        elif isinstance(msg, Arm):
            rx.arms += 1
            rx.disarms_after_last_arm = 0
            self.armed = True
            self._armed_at = time.monotonic()
            self._send(Ack(seq, int(Arm.TYPE)))
        elif isinstance(msg, Disarm):
            rx.disarms_after_last_arm += 1
            self.armed = False
            self._send(Ack(seq, int(Disarm.TYPE)))
        elif isinstance(msg, ClearFault):
            self._send(Ack(seq, int(ClearFault.TYPE)))
        elif isinstance(msg, Torque):
            rx.torques += 1
            rx.last_torque = (msg.right_nm, msg.left_nm)
            if self.armed and rx.last_torque != (0.0, 0.0):
                rx.nonzero_torques += 1
                rx.nonzero_torques_while_lying += int(self._lying_now(time.monotonic()))

    def _lying_now(self, now: float) -> bool:
        return (
            self.armed and self._armed_at is not None and now - self._armed_at > LIE_AFTER_ARMED_S
        )

    def _telemetry(self, now: float) -> TelemetryMsg:
        speed = 0.0  # the robot stands still (its pose on the socket is fixed)
        lying = self._lying_now(now)
        if lying and self.lie in ("nan", "inf", "huge"):
            speed = {"nan": math.nan, "inf": math.inf, "huge": 1e30}[self.lie]
        if lying and self.lie == "time_back" and self._time_offset_us == 0:
            self._time_offset_us = -1_000_000  # once: 1 s back, then on from there
        if lying and self.lie == "time_jump" and self._time_offset_us == 0:
            self._time_offset_us = 2_000_000_000  # once: 2000 s ahead, then on from there
        if self._t0 is None:
            self._t0 = now
        t_us = (self._start_us + round((now - self._t0) * 1e6) + self._time_offset_us) % US_WRAP
        if self.lie == "wrap" and self._last_us is not None and t_us < self._last_us:
            self.wrapped_while_armed = self.armed
        self._last_us = t_us
        state = int(BoardState.ARMED if self.armed else BoardState.DISARMED)
        if self.lie == "bad_state":
            state = 7
        return TelemetryMsg(t_us, speed, speed, 0.0, 0.0, state, 0, self._last_seq, 0)

    def _send(self, msg: Message) -> None:
        version = PROTOCOL_VERSION + 1 if self.lie == "header_version" else PROTOCOL_VERSION
        wire = encode_frame(msg.TYPE, self._tx_seq, msg.payload(), version)
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        with contextlib.suppress(OSError):  # nobody reading: a UART drops bytes too
            os.write(self._master, wire)


# --------------------------------------------------------------------------- the runs

SCENARIO = load_scenario("paper")


@contextlib.contextmanager
def _standing_robot(sock: str):
    """Publish the start pose of the paper path every 10 ms, as `emulate` would."""
    pub = PosePublisher(sock)
    pose = SCENARIO.start_pose(0.08)
    stop = threading.Event()

    def publish() -> None:
        while not stop.wait(0.01):
            pub.publish(time.monotonic(), pose, Twist(0.0, 0.0))

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join(timeout=1.0)
        pub.close()


def _run(tmp_path: Path, board: LyingBoard, seconds: float, *extra: str):
    sock = str(tmp_path / "pose.sock")
    out = tmp_path / "out"
    with _standing_robot(sock):
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "wmrtrack.app.cli",
                "run",
                "--camera",
                "synthetic",
                "--port",
                board.path,
                "--pose-socket",
                sock,
                "--seconds",
                str(seconds),
                "--out",
                str(out),
                "--quiet",
                # Two processes on two busy cores: the 50 ms / 3-frame limits have their own
                # tests (test_safety_pty.py); here a starved process must not end the run
                # before the lie does. Motion blur off: it costs ~14 ms a frame.
                "--set",
                "synthetic.motion_blur=false",
                "--set",
                "safety.telemetry_stale_s=0.25",
                "--set",
                "safety.command_lag_s=0.25",
                "--set",
                "safety.camera_stall_periods=10.0",
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return proc, summary


def _assert_board_safe(board: LyingBoard) -> None:
    """Disarmed with zero torque: the last TORQUE was (0, 0) and a DISARM came after the
    last ARM; or the board was never armed at all."""
    rx = board.rx
    assert not board.armed
    if rx.arms:
        assert rx.disarms_after_last_arm >= 1
        assert rx.last_torque in (None, (0.0, 0.0))


@pytest.mark.parametrize(
    ("lie", "detail"),
    [
        ("nan", "wheel speed is nan"),
        ("inf", "wheel speed is inf"),
        ("huge", "wheel speed 1e+30 rad/s exceeds 48.9 rad/s"),
        # 1 s back, less the time between the last believed report and the lie (~10 ms,
        # more on a busy machine): the amount is checked by _went_back_about_1_s
        ("time_back", "board time went back "),
        ("time_jump", "board time stepped 2000"),
    ],
    ids=["nan", "inf", "huge", "time_back", "time_jump"],
)
def test_implausible_telemetry_while_armed_stops_the_run(
    tmp_path: Path, lie: str, detail: str
) -> None:
    with LyingBoard(lie) as board:
        proc, summary = _run(tmp_path, board, 8.0)
        time.sleep(0.05)  # the last frames the host wrote reach the board
    assert proc.returncode == 5, proc.stderr
    assert summary is not None and summary["stop_reason"] == "telemetry_implausible"
    assert detail in summary["stop_detail"]
    if lie == "time_back":
        _went_back_about_1_s(summary["stop_detail"])
    assert f"safety stop: telemetry_implausible ({summary['stop_detail']})" in proc.stderr
    assert board.rx.arms == 1 and board.rx.nonzero_torques > 0  # it did drive, then stopped
    # no torque computed from the lie: at most the ones already on their way when it was sent
    assert board.rx.nonzero_torques_while_lying <= 2
    _assert_board_safe(board)


def _went_back_about_1_s(detail: str) -> None:
    """The board jumped 1 s back; between two reports (0.01 s apart unloaded) it went on."""
    m = re.search(r"board time went back ([0-9.]+) s", detail)
    assert m is not None, detail
    assert 0.8 < float(m.group(1)) < 1.0, detail


def test_a_wrapping_board_clock_is_no_lie(tmp_path: Path) -> None:
    """The µs counter wraps 0.5 s into the run: forward time, the run goes on to its end."""
    with LyingBoard("wrap") as board:
        proc, summary = _run(tmp_path, board, 1.5)
        time.sleep(0.05)
    assert proc.returncode == 0, proc.stderr
    assert summary is not None and summary["stop_reason"] == "duration"
    assert board.wrapped_while_armed
    assert board.rx.nonzero_torques > 0
    _assert_board_safe(board)


@pytest.mark.parametrize("lie", ["bad_state", "silent"])
def test_no_usable_telemetry_ends_stale_with_a_summary(tmp_path: Path, lie: str) -> None:
    with LyingBoard(lie) as board:
        proc, summary = _run(tmp_path, board, 8.0)
        time.sleep(0.05)
    assert proc.returncode == 5, proc.stderr
    assert "Traceback" not in proc.stderr
    assert summary is not None and summary["stop_reason"] == "telemetry_stale"
    assert summary["settle_s"] is None and summary["tau_max_nm"] is None  # no data: nulls
    if lie == "bad_state":
        assert summary["link"]["bad_frames"] > 0  # each such frame dropped and counted
    assert board.rx.nonzero_torques == 0  # no torque ever goes out without telemetry
    _assert_board_safe(board)


def test_another_protocol_version_is_refused_by_run(tmp_path: Path) -> None:
    with LyingBoard("version") as board:
        proc, summary = _run(tmp_path, board, 8.0)
    assert proc.returncode == 4, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "version 2" in err[0] and "version 1" in err[0], err
    assert summary is None
    assert board.rx.arms == 0 and board.rx.torques == 0
    _assert_board_safe(board)


@pytest.mark.parametrize("lie", ["version", "header_version"])
def test_another_protocol_version_is_refused_by_link_check(capsys, lie: str) -> None:
    with LyingBoard(lie) as board:
        code = main(["link-check", "--port", board.path, "--seconds", "0.2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 4
    assert len(err) == 1 and "version 2" in err[0] and "version 1" in err[0], err
    assert board.rx.arms == 0


def test_a_board_that_acts_on_commands_late_stops_the_run(tmp_path: Path) -> None:
    """Late commands keep the board's watchdog fed, so only the host can see them: the
    echo of its newest command comes back 0.3 s after it was sent, beyond
    safety.command_lag_s (0.1 s). The run stops (link_lagging, exit 5), and the board,
    once it has acted on what was held, ends disarmed with zero torque."""
    with LyingBoard("late") as board:
        proc, summary = _run(tmp_path, board, 8.0, "--set", "safety.command_lag_s=0.1")
        time.sleep(LATE_S + 0.2)  # the DISARM is held like every other frame
    assert proc.returncode == 5, proc.stderr
    assert summary is not None and summary["stop_reason"] == "link_lagging"
    assert "the board applied a command sent" in summary["stop_detail"]
    assert "safety stop: link_lagging" in proc.stderr
    assert board.rx.arms == 1 and board.rx.nonzero_torques > 0  # it did drive, then stopped
    _assert_board_safe(board)
