"""The emulated board's state machine, driven frame by frame on explicit time."""

from __future__ import annotations

import itertools
import math

import pytest

from wmrtrack.control.types import Torques, WheelSpeeds
from wmrtrack.drivers.protocol import (
    Ack,
    Arm,
    BoardState,
    ClearFault,
    Disarm,
    FaultBits,
    FaultMsg,
    FrameDecoder,
    Heartbeat,
    Hello,
    HelloAck,
    Nack,
    NackReason,
    Param,
    ParamGet,
    ParamSet,
    ParamValue,
    TelemetryMsg,
    Torque,
    decode_message,
    encode_message,
)
from wmrtrack.drivers.sim.emulated_board import BoardConfig, EmulatedBoard


class FakeWheels:
    def __init__(self) -> None:
        self.applied: list[Torques] = []
        self.wheel_speeds = WheelSpeeds(3.0, -1.0)

    def apply_torque(self, tau: Torques) -> None:
        self.applied.append(tau)


class Host:
    """Drives a board with messages; collects what it answers."""

    def __init__(self, config: BoardConfig | None = None, **kw) -> None:
        self.wheels = FakeWheels()
        self.board = EmulatedBoard(self.wheels, config, **kw)
        self.dec = FrameDecoder()
        self.seq = 0

    def send(self, msg, t_s: float) -> list:
        self.seq += 1
        return self._decode(self.board.receive(encode_message(msg, self.seq), t_s))

    def update(self, t_s: float) -> list:
        return self._decode(self.board.update(t_s))

    def _decode(self, data: bytes) -> list:
        return [decode_message(f) for f in self.dec.feed(data)]


def armed_host(config: BoardConfig | None = None) -> Host:
    h = Host(config)
    h.send(Hello(), 0.0)
    assert h.send(Arm(), 0.0) == [Ack(2, Arm.TYPE)]
    return h


@pytest.mark.parametrize("watchdog_s", [0.05, 0.1, 0.25])
def test_watchdog_trips_exactly_after_the_last_torque(watchdog_s: float) -> None:
    h = armed_host(BoardConfig(watchdog_s=watchdog_s))
    h.send(Torque(1.0, 1.0), 0.01)
    assert h.board.tau == Torques(1.0, 1.0)
    assert not [m for m in h.update(0.01 + watchdog_s - 1e-6) if isinstance(m, FaultMsg)]
    assert h.board.state is BoardState.ARMED
    faults = [m for m in h.update(0.01 + watchdog_s) if isinstance(m, FaultMsg)]
    # latched on top of the RESET bit the board has reported since it started
    latched = int(FaultBits.WATCHDOG | FaultBits.RESET)
    assert faults == [FaultMsg(round((0.01 + watchdog_s) * 1e6), latched, int(FaultBits.WATCHDOG))]
    assert h.board.state is BoardState.FAULT
    assert h.wheels.applied[-1] == Torques(0.0, 0.0)


def test_heartbeat_keeps_the_session_but_not_the_torque() -> None:
    h = armed_host()
    h.send(Torque(1.0, -1.0), 0.0)
    for k in range(1, 10):
        h.send(Heartbeat(), 0.01 * k)
        h.update(0.01 * k)
    assert h.board.state is BoardState.ARMED
    h.update(0.1)
    assert h.board.state is BoardState.FAULT
    assert h.board.session_open  # telemetry keeps flowing to report the fault
    tel = [m for m in h.update(0.2) if isinstance(m, TelemetryMsg)]
    assert tel and tel[-1].state == BoardState.FAULT and tel[-1].tau_right_nm == 0.0


def test_torque_is_ignored_unless_armed() -> None:
    h = Host()
    h.send(Hello(), 0.0)
    h.send(Torque(1.0, 1.0), 0.0)
    assert h.board.tau == Torques(0.0, 0.0)
    assert h.board.torque_ignored == 1
    h.send(Arm(), 0.0)
    h.send(Disarm(), 0.01)
    h.send(Torque(1.0, 1.0), 0.02)
    assert h.board.tau == Torques(0.0, 0.0)


@pytest.mark.parametrize(
    ("cmd", "limit", "applied"),
    [
        ((1.0, -1.0), 2.0, (1.0, -1.0)),
        ((9.0, -9.0), 2.0, (2.0, -2.0)),
        ((0.3, 5.0), 0.25, (0.25, 0.25)),
    ],
)
def test_torques_are_clamped_to_the_limit(cmd, limit, applied) -> None:
    h = armed_host(BoardConfig(torque_limit_nm=limit))
    h.send(Torque(*cmd), 0.0)
    assert h.board.tau == Torques(*applied)


def test_rearming_needs_clear_fault_then_arm() -> None:
    h = armed_host()
    h.update(0.2)  # watchdog
    assert h.board.state is BoardState.FAULT
    assert h.send(Arm(), 0.21) == [Nack(h.seq, Arm.TYPE, NackReason.FAULT_LATCHED)]
    h.send(Torque(1.0, 1.0), 0.21)
    assert h.board.tau == Torques(0.0, 0.0)
    h.send(ClearFault(), 0.22)
    assert (h.board.state, h.board.faults) == (BoardState.DISARMED, FaultBits.NONE)
    h.send(Torque(1.0, 1.0), 0.22)  # cleared is not armed
    assert h.board.tau == Torques(0.0, 0.0)
    assert h.send(Arm(), 0.23) == [Ack(h.seq, Arm.TYPE)]
    h.send(Torque(1.0, 1.0), 0.23)
    assert h.board.tau == Torques(1.0, 1.0)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_non_finite_torque_latches_a_fault(bad) -> None:
    h = armed_host()
    h.send(Torque(0.5, 0.5), 0.0)
    replies = h.send(Torque(*bad), 0.01)
    assert [type(m) for m in replies] == [FaultMsg]
    assert h.board.faults == FaultBits.BAD_TORQUE | FaultBits.RESET
    assert h.board.tau == Torques(0.0, 0.0)


def test_hello_disarms_a_board_left_armed() -> None:
    h = armed_host()
    h.send(Torque(1.0, 1.0), 0.0)
    (ack,) = h.send(Hello(), 0.01)
    assert isinstance(ack, HelloAck) and ack.protocol_version == 1
    assert h.board.state is BoardState.DISARMED and h.board.tau == Torques(0.0, 0.0)


@pytest.mark.parametrize(
    ("param", "value", "ok"),
    [
        (Param.TORQUE_LIMIT_NM, 1.5, True),
        (Param.TORQUE_LIMIT_NM, 0.0, False),
        (Param.TORQUE_LIMIT_NM, 50.0, False),
        (Param.WATCHDOG_S, 0.05, True),
        (Param.WATCHDOG_S, 5.0, False),
        (Param.TELEMETRY_RATE_HZ, 500.0, True),
        (Param.TELEMETRY_RATE_HZ, math.nan, False),
        (Param.SESSION_TIMEOUT_S, 2.0, True),
    ],
)
def test_param_set_validates_and_get_reads_back(param: Param, value: float, ok: bool) -> None:
    h = Host()
    before = h.board.params[param]
    (reply,) = h.send(ParamSet(param, value), 0.0)
    if ok:
        assert reply == ParamValue(param, pytest.approx(value, rel=1e-6))
    else:
        assert reply == Nack(h.seq, ParamSet.TYPE, NackReason.BAD_VALUE)
    (got,) = h.send(ParamGet(param), 0.0)
    assert got.value == pytest.approx(value if ok else before, rel=1e-6)


def test_params_cannot_change_while_armed_and_unknown_ones_are_refused() -> None:
    h = armed_host()
    assert h.send(ParamSet(Param.TORQUE_LIMIT_NM, 1.0), 0.0)[0].reason == NackReason.NOT_DISARMED
    assert h.send(ParamGet(99), 0.0)[0].reason == NackReason.UNKNOWN_PARAM


@pytest.mark.parametrize("rate_hz", [50.0, 200.0, 500.0])
def test_telemetry_rate_and_content(rate_hz: float) -> None:
    h = Host(BoardConfig(telemetry_rate_hz=rate_hz, session_timeout_s=10.0))
    h.send(Hello(), 0.0)
    tel = []
    t = 0.0
    while t <= 1.0 + 1e-12:  # jump from deadline to deadline, as the simulator does
        tel += [m for m in h.update(t) if isinstance(m, TelemetryMsg)]
        t = h.board.next_deadline_s()
    assert len(tel) == round(rate_hz) + 1  # t = 0 and every period up to 1 s inclusive
    assert (tel[0].right_radps, tel[0].left_radps) == (3.0, -1.0)
    assert tel[-1].board_time_us == 1_000_000
    assert tel[-1].last_seq == h.seq


class TurningWheels(FakeWheels):
    """Wheels at a constant 4 rad/s whose angles follow the board's clock."""

    def __init__(self) -> None:
        super().__init__()
        self.t_s = 0.0

    @property
    def wheel_angles_rad(self) -> tuple[float, float]:
        return 4.0 * self.t_s, 4.0 * self.t_s


def test_a_late_board_measures_its_encoders_over_at_least_half_a_period() -> None:
    """A thread that runs late (a busy machine) must not read one count over 0.1 ms as
    60 rad/s (seen as a telemetry_implausible stop with both cores busy), nor slow down."""
    wheels = TurningWheels()
    board = EmulatedBoard(
        wheels,
        BoardConfig(telemetry_rate_hz=200.0, encoder_counts_per_rev=1024, session_timeout_s=99.0),
    )
    dec = FrameDecoder()
    board.receive(encode_message(Hello(), 1), 0.0)
    period, quantum = 0.005, 2.0 * math.pi / 1024
    # the thread wakes at each deadline, but now and then 0.1-4.9 ms late
    lateness = [0.0, 0.0049, 0.0, 0.0047, 0.0001, 0.0, 0.0042, 0.0, 0.0, 0.0031]
    stamps, speeds = [], []
    for k in range(400):
        t = board.next_deadline_s() + lateness[k % len(lateness)]
        wheels.t_s = t
        for f in dec.feed(board.update(t)):
            m = decode_message(f)
            stamps.append(m.board_time_us * 1e-6)
            speeds.append(m.right_radps)
    assert min(b - a for a, b in itertools.pairwise(stamps)) < 0.001  # reports did bunch up
    # whole counts over at least half a period: within two quanta of a period of the truth
    assert max(abs(w - 4.0) for w in speeds[1:]) <= 2 * quantum / period + 1e-9
    # the schedule keeps its phase: a late report does not delay the ones after it
    assert len(stamps) / stamps[-1] == pytest.approx(200.0, rel=0.02)


def test_telemetry_stops_when_the_session_times_out() -> None:
    h = Host(BoardConfig(session_timeout_s=0.5))
    assert h.update(0.1) == []  # no session before the host speaks
    h.send(Heartbeat(), 0.2)
    assert h.update(0.2)
    h.update(0.7 - 1e-6)
    assert h.board.session_open
    h.update(0.7)
    assert not h.board.session_open and h.update(0.8) == []


def test_noise_is_seeded() -> None:
    def run(seed: int) -> list[float]:
        h = Host(seed=seed, telemetry_noise_radps=0.1)
        h.send(Hello(), 0.0)
        return [m.right_radps for t in (0.0, 0.005, 0.01) for m in h.update(t)]

    assert run(1) == run(1) != run(2)


def test_garbage_and_malformed_frames_are_counted_in_telemetry() -> None:
    h = Host()
    h.send(Hello(), 0.0)
    h.board.receive(b"\x00\x07\x01\x02\x03\x00", 0.0)  # bad COBS / length
    replies = h._decode(
        h.board.receive(encode_message(TelemetryMsg(0, 0, 0, 0, 0, 0, 0, 0, 0), 9), 0.0)
    )
    assert replies == [Nack(9, TelemetryMsg.TYPE, NackReason.UNKNOWN_TYPE)]
    (tel,) = h.update(0.0)
    assert tel.rx_errors == 1  # only the undecodable frame; the misdirected one was nacked


def test_a_started_board_reports_reset_until_clear_fault_and_it_blocks_nothing() -> None:
    h = Host()
    h.send(Hello(), 0.0)
    (tel,) = h.update(0.0)
    assert tel.faults == FaultBits.RESET and tel.state == BoardState.DISARMED
    assert h.send(Arm(), 0.0) == [Ack(h.seq, Arm.TYPE)]  # RESET alone does not block ARM
    h.send(Disarm(), 0.001)
    h.send(ClearFault(), 0.002)
    assert h.board.faults == FaultBits.NONE
    off = Host(BoardConfig(report_reset=False))
    assert off.board.faults == FaultBits.NONE
