"""Telemetry the loop must not believe, and boards the host must not use, below the CLI.

The pure check (`telemetry_problem`), the host's unwrapping of the board clock, its refusal
of another protocol version and of undefined state bytes, the limit's configuration, the
summary of a run that logged nothing, and the simulation going through the same loop: the
board lies through the real codec on simulated time. The same lies on a pty against
`wmrtrack run` are in test_lying_board.py.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wmrtrack.app.config import load_config, wheel_speed_limit_radps
from wmrtrack.app.errors import UserError
from wmrtrack.app.loop import SAFETY_STOPS, telemetry_problem
from wmrtrack.app.runlog import FIELDS, records_to_columns
from wmrtrack.app.sim.loop import run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary
from wmrtrack.control.types import Torques
from wmrtrack.drivers.interfaces import Telemetry
from wmrtrack.drivers.link_host import LinkHost
from wmrtrack.drivers.protocol import (
    PROTOCOL_VERSION,
    BoardState,
    FrameDecoder,
    HelloAck,
    MsgType,
    TelemetryMsg,
    Torque,
    encode_frame,
    encode_message,
)
from wmrtrack.drivers.sim.sim_link import ProtocolSimLink

SCENARIO = load_scenario("paper")
CFG = load_config()
LIMIT = wheel_speed_limit_radps(CFG)


def _tel(
    right: float = 1.0, left: float = 1.0, board_t_s: float = 1.0, received_t_s: float = 0.0
) -> Telemetry:
    return Telemetry(board_t_s, received_t_s, right, left, True)


# --------------------------------------------------------------------------- the check


def test_the_default_limit_comes_from_the_limits() -> None:
    # 1.5·(v_max + b·ω_max)/r with the paper's robot and limits
    assert LIMIT == pytest.approx(1.5 * (0.5 + 0.105 * 3.0) / 0.025) == pytest.approx(48.9)
    faster = load_config(overrides=["limits.v_max_mps=1.0"])
    assert wheel_speed_limit_radps(faster) == pytest.approx(1.5 * (1.0 + 0.315) / 0.025)
    fixed = load_config(overrides=["safety.max_wheel_speed_radps=30.0"])
    assert wheel_speed_limit_radps(fixed) == 30.0


@pytest.mark.parametrize("bad", ["-1.0", "nan", "inf"])
def test_the_limit_must_be_finite_and_not_negative(bad: str) -> None:
    with pytest.raises(UserError, match="max_wheel_speed_radps"):
        load_config(overrides=[f"safety.max_wheel_speed_radps={bad}"])


@pytest.mark.parametrize(
    ("tel", "prev", "says"),
    [
        (_tel(right=math.nan), None, "right wheel speed is nan"),
        (_tel(left=-math.inf), None, "left wheel speed is -inf"),
        (_tel(right=1e30), None, "exceeds"),
        (_tel(left=-(LIMIT + 0.1)), None, "exceeds"),
        (_tel(board_t_s=0.5), 1.0, "went back 0.5"),
        (_tel(board_t_s=1.0), 1.0, "did not advance"),
        (_tel(board_t_s=math.nan), None, "board time is nan"),
    ],
)
def test_implausible_samples_say_why(tel: Telemetry, prev: float | None, says: str) -> None:
    assert says in telemetry_problem(tel, prev, LIMIT)


@pytest.mark.parametrize(
    ("tel", "prev"),
    [(_tel(), None), (_tel(LIMIT, -LIMIT), 0.999), (_tel(0.0, 0.0, 1e-6), 0.0)],
)
def test_plausible_samples_pass(tel: Telemetry, prev: float | None) -> None:
    assert telemetry_problem(tel, prev, LIMIT) == ""


def test_a_board_clock_that_runs_ahead_of_the_host_is_implausible() -> None:
    """The board's clock may lag the host's arrival times (a late read), never lead them by
    more than MAX_BOARD_CLOCK_LEAD_S: +2000 s in 5 ms of host time is a lie (it passed),
    and so is a jump back of 3000 s, which the link unwraps to +1295 s."""
    prev = _tel(board_t_s=10.0, received_t_s=100.0)
    jump = _tel(board_t_s=2010.0, received_t_s=100.005)
    assert "stepped 2000 s while the host's moved 0.005 s" in telemetry_problem(
        jump, prev.board_t_s, LIMIT, prev.received_t_s
    )
    wrapped = _tel(board_t_s=10.0 + 1295.0, received_t_s=100.005)
    assert "stepped" in telemetry_problem(wrapped, prev.board_t_s, LIMIT, prev.received_t_s)
    # a host that read late (host time moved more than board time) or in a burst
    late = _tel(board_t_s=10.005, received_t_s=100.4)
    assert telemetry_problem(late, prev.board_t_s, LIMIT, prev.received_t_s) == ""
    burst = _tel(board_t_s=10.3, received_t_s=100.0)
    assert telemetry_problem(burst, prev.board_t_s, LIMIT, prev.received_t_s) == ""


def test_an_implausible_sample_is_a_safety_stop() -> None:
    assert "telemetry_implausible" in SAFETY_STOPS


# --------------------------------------------------------------------------- the host


class _Host:
    """A LinkHost on a hand-moved clock, fed board messages directly."""

    def __init__(self) -> None:
        self.t = 0.0
        self.sent = FrameDecoder()
        self.frames: list[int] = []
        self.host = LinkHost(self._write, lambda: self.t)
        self.host.connect()
        self.seq = 0

    def _write(self, data: bytes) -> None:
        self.frames += [f.msg_type for f in self.sent.feed(data)]

    def board(self, msg, version: int = PROTOCOL_VERSION) -> None:
        self.host.feed(encode_frame(msg.TYPE, self.seq, msg.payload(), version))
        self.seq += 1

    def telemetry(self, t_us: int, state: int = BoardState.DISARMED) -> None:
        self.board(TelemetryMsg(t_us, 0.0, 0.0, 0.0, 0.0, int(state), 0, 0, 0))


def test_the_board_clock_unwraps_forward_and_a_step_back_stays_one() -> None:
    h = _Host()
    seen = []
    # wrap, on, back a little, on, then back across the wrap (not 71 min forward)
    for t_us in (0xFFFF_FF00, 0x0000_0100, 0x0000_0200, 0x0000_0150, 0x0000_0300, 0xFFFF_FF80):
        h.telemetry(t_us)
        seen.append(h.host.telemetry().board_t_s)
    base = 0xFFFF_FF00 * 1e-6
    expected = [0.0, 0x200, 0x300, 0x250, 0x400, 0x80]
    assert seen == pytest.approx([base + us * 1e-6 for us in expected], abs=1e-9)


def test_an_undefined_state_byte_is_dropped_and_counted_like_a_crc_error() -> None:
    h = _Host()
    wire = bytearray(encode_message(TelemetryMsg(5, 1.0, 1.0, 0.0, 0.0, 1, 0, 0, 0), 0))
    wire[12] ^= 0x10  # a bit flip inside the payload: a CRC error
    h.host.feed(bytes(wire))
    assert h.host.decoder.stats.bad_crc == 1
    h.telemetry(10, state=7)
    h.telemetry(20, state=255)
    health = h.host.health()  # used to raise ValueError on the state byte
    assert h.host.telemetry() is None
    assert health.bad_frames == 3 and health.board_state is None
    h.telemetry(30, state=BoardState.DISARMED)
    assert h.host.telemetry() is not None  # a good frame after them is believed


def test_a_board_of_another_protocol_version_is_never_armed() -> None:
    h = _Host()
    h.board(HelloAck(PROTOCOL_VERSION + 1, 0, 1, 0, 7))
    h.telemetry(10, state=BoardState.DISARMED)
    before = len(h.frames)
    h.host.arm()
    assert MsgType.ARM not in h.frames[before:]
    assert not h.host.send_torque(0.5, 0.5)
    refusal = h.host.health().refusal
    assert f"protocol version {PROTOCOL_VERSION + 1}" in refusal and "version 1" in refusal
    # the right version (another board on a replug) takes the refusal back
    h.board(HelloAck(PROTOCOL_VERSION, 0, 1, 0, 8))
    h.host.arm()
    assert MsgType.ARM in h.frames[before:]


def test_frames_of_another_header_version_are_counted_with_that_version() -> None:
    dec = FrameDecoder()
    dec.feed(encode_frame(MsgType.HELLO_ACK, 0, HelloAck(2, 0, 1, 0, 7).payload(), version=2))
    assert dec.stats.bad_version == 1 and dec.stats.last_bad_version == 2


# --------------------------------------------------------------------------- the summary


def test_a_run_that_logged_nothing_has_null_figures_with_the_usual_keys() -> None:
    res = run_sim(CFG, SCENARIO, duration_s=0.5)
    full = control_summary(
        records_to_columns(res.records), SCENARIO.path, CFG.reference, CFG.robot.point_offset_m
    )
    empty_cols = {name: np.array([], dtype=object if name == "phase" else float) for name in FIELDS}
    empty = control_summary(empty_cols, SCENARIO.path, CFG.reference, CFG.robot.point_offset_m)
    assert empty.keys() == full.keys()
    assert empty["errors_after_settle"].keys() == full["errors_after_settle"].keys()
    assert empty["settle_s"] is None and empty["tau_max_nm"] is None
    assert all(v is None for v in empty["errors_after_settle"].values())


# --------------------------------------------------------------------------- sim


class _LyingSimBoard:
    """run_sim's protocol link with the emulated board lying from ``t_lie`` on: its
    TELEMETRY messages are altered by ``lie`` before they are encoded."""

    def __init__(self, lie, t_lie: float = 2.0, clock_offset_s: float = 0.0) -> None:
        self.lie, self.t_lie, self.offset = lie, t_lie, clock_offset_s
        self.link: ProtocolSimLink | None = None

    def __call__(self, plant) -> ProtocolSimLink:
        self.link = link = ProtocolSimLink(plant, telemetry_rate_hz=CFG.rates.telemetry_hz)
        board = link.board
        board._t0_s -= self.offset  # where the board's µs counter starts
        honest = board._telemetry

        def telemetry(t_s: float) -> TelemetryMsg:
            msg = honest(t_s)
            return self.lie(msg) if t_s >= self.t_lie else msg

        board._telemetry = telemetry
        return link


@pytest.mark.parametrize(
    "lie",
    [
        lambda m: dataclasses.replace(m, right_radps=math.nan),
        lambda m: dataclasses.replace(m, left_radps=1e30),
        lambda m: dataclasses.replace(m, board_time_us=(m.board_time_us - 500_000) % 2**32),
    ],
    ids=["nan", "huge", "time_back"],
)
def test_sim_stops_on_implausible_telemetry_at_the_first_lie(lie) -> None:
    board = _LyingSimBoard(lie)
    res = run_sim(CFG, SCENARIO, link_factory=board, duration_s=4.0)
    assert res.stop_reason == "telemetry_implausible"
    t_stop = next(r.t_s for r in res.records if r.phase == "stopped")
    assert 2.0 <= t_stop <= 2.0 + 2 / CFG.rates.telemetry_hz  # the first lying sample
    # nothing of a lie reaches the log (1e30 would) or the motors
    logged = [w for r in res.records for w in (r.wheel_r_radps, r.wheel_l_radps)]
    assert max(abs(w) for w in logged if math.isfinite(w)) < 10.0
    assert (res.records[-1].tau_r_nm, res.records[-1].tau_l_nm) == (0.0, 0.0)
    assert board.link.board.state is not BoardState.ARMED
    assert board.link.plant.torque == Torques(0.0, 0.0)


def test_sim_through_a_wrap_of_the_board_clock_goes_on() -> None:
    # the 32-bit µs counter starts 1 s before its wrap
    board = _LyingSimBoard(lambda m: m, clock_offset_s=(2**32 - 1_000_000) * 1e-6)
    res = run_sim(CFG, SCENARIO, link_factory=board, duration_s=3.0)
    assert res.stop_reason == "duration"
    assert res.records[-1].t_s >= 2.9


# --------------------------------------------------------------------------- command lag


def test_a_reports_command_age_is_measured_on_the_host_clock_alone() -> None:
    """The age of the newest command a report echoes: its arrival minus when the host sent
    that command; NaN before the host sent it."""
    h = _Host()
    h.board(TelemetryMsg(10, 0.0, 0.0, 0.0, 0.0, 0, 0, 7, 0))
    assert math.isnan(h.host.telemetry().command_age_s)  # seq 7 was never sent
    h.t = 1.0
    seq = h.host._send(Torque(0.0, 0.0))
    h.t = 1.25
    h.board(TelemetryMsg(20, 0.0, 0.0, 0.0, 0.0, 0, 0, seq, 0))
    assert h.host.telemetry().command_age_s == pytest.approx(0.25)
    assert h.host.telemetry().command_sent_t_s == 1.0
    h.t = 1.27  # the same echo again, later: the command it stands for is older still
    h.board(TelemetryMsg(30, 0.0, 0.0, 0.0, 0.0, 0, 0, seq, 0))
    assert h.host.telemetry().command_age_s == pytest.approx(0.27)


@pytest.mark.parametrize(
    ("age_s", "sent_t_s", "stops"),
    [
        (0.02, 0.5, False),
        (0.099, 0.5, False),
        (0.15, 0.5, True),
        # a heartbeat from before the run (the host sends one every 0.1 s while idle): the
        # board has not echoed the run's ARM yet, and nothing of the run is late
        (0.15, -0.14, False),
    ],
)
def test_the_loop_stops_on_a_command_older_than_the_limit(
    age_s: float, sent_t_s: float, stops: bool
) -> None:
    from wmrtrack.app.loop import TrackingLoop
    from wmrtrack.app.replay import ReplayLink

    loop = TrackingLoop(CFG, SCENARIO.path, ReplayLink())
    loop.start(0.0)
    tel = dataclasses.replace(
        _tel(), received_t_s=0.01, command_age_s=age_s, command_sent_t_s=sent_t_s
    )
    loop.on_telemetry(tel, 0.01)
    assert (loop.stop_reason == "link_lagging") is stops
    assert "link_lagging" in SAFETY_STOPS
    if stops:
        assert "150 ms earlier (limit 100 ms)" in loop.stop_detail
