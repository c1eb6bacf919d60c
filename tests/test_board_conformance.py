"""One conformance suite for every board: the Python emulated board (drivers/sim/) and the C
firmware's hw=sim build running in QEMU (firmware/, drivers/sim/qemu_board.py), each behind
a real pseudo-terminal, held to docs/protocol.md by the same tests.

Wall-clock tests: the peers run on the machine's clock like a real board, so the time limits
are the protocol's with a named scheduling allowance. One test runs the firmware on QEMU's
instruction counter (-icount), where its watchdog is exact to the tick in its own timestamps.
"""

from __future__ import annotations

import itertools
import math
import random
import select
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest
import serial
from firmware_build import require_firmware
from watchdog_timing import STATE_WAIT_S, assert_watchdog_timing, run_torque

from wmrtrack.control.types import Pose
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
    Message,
    Nack,
    NackReason,
    Param,
    ParamGet,
    ParamSet,
    ParamValue,
    TelemetryMsg,
    Torque,
    decode_message,
    encode_frame,
    encode_message,
)
from wmrtrack.drivers.serial_link import SerialLink
from wmrtrack.drivers.sim.board_server import BoardServer
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.sim.qemu_board import QemuBoard

TELEMETRY_PERIOD_S = 1.0 / 200.0
SCHED_ALLOWANCE_S = 0.015  # [s] board thread or QEMU, reader and test share 2 busy cores
# [s] the firmware in QEMU adds its 5 ms tick (the watchdog is checked once a tick) and its
# guest clock's lag behind the wall on a busy host (QEMU restarts SysTick late: ~3 % measured
# at load 6 on 2 cores, 5 % allowed, 5 ms of 100)
FIRMWARE_ALLOWANCE_S = 0.005 + 0.005
# the Python board's own share of the watchdog's bound: none beyond its period (it checks
# the watchdog when it wakes); its scheduling is met by retrying (tests/watchdog_timing.py)
PYTHON_ALLOWANCE_S = 0.0


@dataclass
class Peer:
    kind: str  # "python" or "firmware"
    path: str  # the pty a host opens

    @property
    def allowance_s(self) -> float:
        return FIRMWARE_ALLOWANCE_S if self.kind == "firmware" else PYTHON_ALLOWANCE_S


@pytest.fixture(params=["python", "firmware"])
def peer(request) -> Iterator[Peer]:
    if request.param == "python":
        with BoardServer(RobotPlant(PlantConfig(), Pose(0.0, 0.0, 0.0))) as srv:
            yield Peer("python", srv.path)
    else:
        build = require_firmware()
        with QemuBoard(build / "sim.elf") as q:
            yield Peer("firmware", q.link_path)


class Raw:
    """A bare host: frames by hand, every answer kept with its arrival time."""

    def __init__(self, path: str) -> None:
        self.ser = serial.Serial(path, baudrate=921_600, timeout=0, exclusive=True)
        self.dec = FrameDecoder()
        self.seq = 0
        self.got: list[tuple[float, Message]] = []
        self.mark = 0  # wait() looks at what arrived since the last write
        self.write(b"\x00")

    def write(self, data: bytes) -> None:
        self.pump()
        self.mark = len(self.got)
        self.ser.write(data)

    def send(self, msg: Message) -> int:
        seq = self.seq
        self.write(encode_message(msg, seq))
        self.seq = (seq + 1) & 0xFFFF
        return seq

    def pump(self, wait_s: float = 0.0) -> None:
        ready, _, _ = select.select([self.ser.fileno()], [], [], wait_s)
        if ready:
            data = self.ser.read(65536)
            now = time.monotonic()
            for frame in self.dec.feed(data):
                self.got.append((now, decode_message(frame)))

    # 3 s: an answer is no real-time promise (the timing tests below state theirs), and QEMU
    # with both cores busy was seen to take over 1 s for one
    def wait(self, pred: Callable[[Message], bool], timeout_s: float = 3.0) -> Message:
        start = self.mark
        deadline = time.monotonic() + timeout_s
        while True:
            for _, msg in self.got[start:]:
                if pred(msg):
                    return msg
            start = len(self.got)
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no such message within {timeout_s} s")
            self.pump(min(left, 0.01))

    def telemetry_after(self, seq: int, timeout_s: float = 3.0) -> TelemetryMsg:
        """The first TELEMETRY that has processed the frame ``seq`` (and everything before)."""
        return self.wait(
            lambda m: isinstance(m, TelemetryMsg) and ((m.last_seq - seq) & 0xFFFF) < 0x8000,
            timeout_s,
        )

    def close(self) -> None:
        self.ser.close()


@pytest.fixture
def raw(peer: Peer) -> Iterator[Raw]:
    r = Raw(peer.path)
    r.send(Hello())
    r.wait(lambda m: isinstance(m, HelloAck))
    yield r
    r.close()


def is_(cls, **fields) -> Callable[[Message], bool]:
    return lambda m: isinstance(m, cls) and all(getattr(m, k) == v for k, v in fields.items())


# ---------------------------------------------------------------------- protocol


def test_hello_names_protocol_1_and_telemetry_flows_at_200_hz(peer: Peer) -> None:
    """200 Hz exactly on the board's own clock; on the wall clock within 10 % for the Python
    board and 25 % for QEMU, whose guest clock lags the wall on a busy host (SysTick restarted
    late every period: 3 % at load 5, 14 % seen at load 10 on 2 cores)."""
    with SerialLink(peer.path) as link:
        v = link.hello()
        assert v.protocol_version == 1
        times = []
        on_telemetry = link.host._on_telemetry

        def tap(msg: TelemetryMsg, now: float) -> None:
            times.append(msg.board_time_us)
            on_telemetry(msg, now)

        link.host._on_telemetry = tap
        time.sleep(0.6)
        h = link.health()
        assert h.telemetry_rate_hz == pytest.approx(
            200.0, rel=0.1 if peer.kind == "python" else 0.25
        )
        assert h.board_state is BoardState.DISARMED and h.bad_frames == 0 and h.lost_frames == 0
        steps = {b - a for a, b in itertools.pairwise(times)}
        if peer.kind == "firmware":
            assert steps == {5000}  # to the µs on its own clock
        else:
            assert max(steps) <= 5000 + SCHED_ALLOWANCE_S * 1e6


def test_a_started_board_reports_reset_until_clear_fault_and_it_blocks_nothing(raw) -> None:
    tel = raw.telemetry_after(0)
    assert tel.faults == FaultBits.RESET and tel.state == BoardState.DISARMED
    seq = raw.send(Arm())
    raw.wait(is_(Ack, seq=seq, msg_type=Arm.TYPE))  # RESET alone does not block ARM
    raw.send(Disarm())
    seq = raw.send(ClearFault())
    raw.wait(is_(Ack, seq=seq, msg_type=ClearFault.TYPE))
    tel = raw.telemetry_after(seq)
    assert tel.faults == 0 and tel.state == BoardState.DISARMED


def test_torque_is_applied_only_armed_clamped_to_the_limit_and_zeroed_by_disarm(raw) -> None:
    raw.send(ClearFault())
    tel = raw.telemetry_after(raw.send(Torque(1.0, 1.0)))
    assert (tel.tau_right_nm, tel.tau_left_nm, tel.state) == (0.0, 0.0, BoardState.DISARMED)
    raw.send(Arm())
    tel = raw.telemetry_after(raw.send(Torque(7.0, -7.0)))
    assert (tel.tau_right_nm, tel.tau_left_nm, tel.state) == (5.0, -5.0, BoardState.ARMED)
    tel = raw.telemetry_after(raw.send(Torque(0.5, -0.25)))
    assert (tel.tau_right_nm, tel.tau_left_nm) == (0.5, -0.25)
    tel = raw.telemetry_after(raw.send(Disarm()))
    assert (tel.tau_right_nm, tel.tau_left_nm, tel.state) == (0.0, 0.0, BoardState.DISARMED)


def test_parameters_defaults_ranges_and_refusals(raw) -> None:
    defaults = {
        Param.TORQUE_LIMIT_NM: 5.0,
        Param.WATCHDOG_S: 0.1,
        Param.TELEMETRY_RATE_HZ: 200.0,
        Param.SESSION_TIMEOUT_S: 1.0,
    }
    for param, value in defaults.items():
        raw.send(ParamGet(param))
        got = raw.wait(is_(ParamValue, param=param))
        assert got.value == pytest.approx(value, rel=1e-6)
    raw.send(ParamSet(Param.TORQUE_LIMIT_NM, 2.0))
    assert raw.wait(is_(ParamValue, param=Param.TORQUE_LIMIT_NM)).value == 2.0
    for msg, reason in [
        (ParamSet(Param.TORQUE_LIMIT_NM, 10.5), NackReason.BAD_VALUE),
        (ParamSet(Param.WATCHDOG_S, math.nan), NackReason.BAD_VALUE),
        (ParamSet(Param.TELEMETRY_RATE_HZ, 0.5), NackReason.BAD_VALUE),
        (ParamGet(9), NackReason.UNKNOWN_PARAM),
    ]:
        seq = raw.send(msg)
        assert raw.wait(is_(Nack, seq=seq)).reason == reason
    before = raw.telemetry_after(raw.seq - 1).rx_errors
    # malformed messages: an unknown type and an ARM with a payload
    seq = raw.seq
    # one write: wait() looks at what arrived since the last write, and a board that
    # answered the first frame before a second write (a slow test process on a busy
    # machine) had its NACK counted as old
    raw.write(encode_frame(0x20, seq, b"") + encode_frame(Arm.TYPE, seq + 1, b"\x01"))
    raw.seq += 2
    assert raw.wait(is_(Nack, seq=seq)).reason == NackReason.UNKNOWN_TYPE
    assert raw.wait(is_(Nack, seq=seq + 1)).reason == NackReason.BAD_LENGTH
    assert raw.telemetry_after(seq + 1).rx_errors == before + 2
    raw.send(ClearFault())
    raw.send(Arm())
    raw.send(Torque(0.0, 0.0))
    seq = raw.send(ParamSet(Param.WATCHDOG_S, 0.2))
    assert raw.wait(is_(Nack, seq=seq)).reason == NackReason.NOT_DISARMED
    raw.send(Disarm())


def test_a_non_finite_torque_latches_bad_torque(raw) -> None:
    raw.send(ClearFault())
    raw.send(Arm())
    raw.send(Torque(0.5, 0.5))
    raw.send(Torque(math.nan, 0.0))
    fault = raw.wait(lambda m: isinstance(m, FaultMsg))
    assert fault.new_fault == FaultBits.BAD_TORQUE and fault.faults == FaultBits.BAD_TORQUE
    tel = raw.telemetry_after(raw.seq - 1)
    assert tel.state == BoardState.FAULT and (tel.tau_right_nm, tel.tau_left_nm) == (0.0, 0.0)


# ---------------------------------------------------------------------- watchdog, faults


def armed_link(path: str) -> SerialLink:
    link = SerialLink(path).open()
    link.hello()
    link.clear_fault()
    link.arm()
    assert link.wait_for(lambda: link.health().armed, STATE_WAIT_S)
    return link


def test_watchdog_zeroes_torque_no_sooner_than_100ms_and_within_one_period_more(peer) -> None:
    """Timed on the board's clock, best of three (tests/watchdog_timing.py). The firmware's
    allowance is its 5 ms tick (the watchdog is checked once a tick) and its guest clock's
    lag behind the wall on a busy host."""
    link = armed_link(peer.path)
    try:
        assert_watchdog_timing(link, peer.allowance_s, peer.kind)
    finally:
        link.close()


def test_rearming_after_a_fault_needs_clear_fault_then_arm(peer) -> None:
    link = armed_link(peer.path)
    try:
        run_torque(link, 0.05)
        assert link.wait_for(lambda: link.health().board_state is BoardState.FAULT, 1.0)
        link.arm()
        assert link.wait_for(lambda: "FAULT_LATCHED" in link.health().refusal, STATE_WAIT_S)
        assert link.send_torque(0.2, 0.2) is False
        link.clear_fault()
        assert link.wait_for(lambda: link.health().board_state is BoardState.DISARMED, STATE_WAIT_S)
        assert link.send_torque(0.2, 0.2) is False  # cleared is not armed
        link.arm()
        assert link.wait_for(lambda: link.health().armed, STATE_WAIT_S)

        def applied() -> bool:
            # torque on until a report shows it applied: QEMU's USART can hold a TORQUE
            # tens of ms, and the newest report after 50 ms of torque once still read 0
            link.send_torque(0.3, 0.3)
            return link.host.board_telemetry().tau_right_nm == pytest.approx(0.3, rel=1e-6)

        assert link.wait_for(applied, STATE_WAIT_S)
    finally:
        link.close()


def test_host_unplugged_while_armed_faults_and_a_reconnect_comes_back_disarmed(peer) -> None:
    raw = Raw(peer.path)
    raw.send(Hello())
    raw.send(ClearFault())
    raw.send(Arm())
    for _ in range(10):
        raw.send(Torque(0.3, 0.3))
        time.sleep(TELEMETRY_PERIOD_S)
    assert raw.telemetry_after(raw.seq - 1).state == BoardState.ARMED
    raw.close()  # the cable is pulled: no DISARM, the torque just stops coming
    time.sleep(0.3)
    with SerialLink(peer.path) as link:
        link.hello()
        assert link.wait_for(lambda: link.health().board_state is not None, STATE_WAIT_S)
        h = link.health()
        # the watchdog latched while nobody was there, and the fault outlived the session
        assert h.board_state is BoardState.FAULT and h.faults & FaultBits.WATCHDOG
        assert link.host.board_telemetry().tau_right_nm == 0.0
        assert link.send_torque(0.2, 0.2) is False
        link.clear_fault()
        link.arm()
        assert link.wait_for(lambda: link.health().armed, STATE_WAIT_S)
        # at most one bad frame: the fragment of the report the board was sending when the
        # host attached (the pty kept what the unplugged host had not read; seen with both
        # cores busy)
        assert h.reconnects == 0 and h.bad_frames <= 1


# ---------------------------------------------------------------------- a noisy line


def flipped(wire: bytes) -> bytes:
    """Every single-bit flip of the frame's inner bytes (delimiters kept), one after another."""
    out = bytearray()
    for i in range(1, len(wire) - 1):
        for bit in range(8):
            bad = bytearray(wire)
            bad[i] ^= 1 << bit
            out += bad
    return bytes(out)


def test_bit_flips_are_dropped_and_counted_exactly_and_never_acted_on(raw) -> None:
    raw.send(ClearFault())
    base = raw.telemetry_after(raw.seq - 1)
    stream = (
        b"\x00"
        + flipped(encode_message(Arm(), 0x4000))
        + flipped(encode_message(ParamSet(Param.TORQUE_LIMIT_NM, 1.0), 0x4001))
    )
    ref = FrameDecoder()
    assert ref.feed(stream) == []  # not one flip makes a valid frame
    raw.write(stream)
    # 2.2 KB: up to a second through QEMU's USART on a busy machine
    tel = raw.telemetry_after(raw.send(Heartbeat()), timeout_s=10.0)
    assert tel.state == BoardState.DISARMED and tel.faults == 0
    assert tel.rx_errors - base.rx_errors == ref.stats.dropped
    raw.send(ParamGet(Param.TORQUE_LIMIT_NM))
    assert raw.wait(is_(ParamValue, param=Param.TORQUE_LIMIT_NM)).value == 5.0


def test_a_256_kib_random_burst_changes_nothing_and_the_board_answers_after_it(raw) -> None:
    rng = random.Random(16)
    burst = rng.randbytes(256 * 1024)
    ref = FrameDecoder()  # the count the board must reach: the same bytes, decoded here
    raw.send(ClearFault())
    base = raw.telemetry_after(raw.seq - 1)
    t0 = time.monotonic()
    for k in range(0, len(burst), 4096):
        raw.write(burst[k : k + 4096])
        assert ref.feed(burst[k : k + 4096]) == []
        raw.pump()  # keep reading, as any host does
        if k % (64 * 1024) == 0:
            seq = raw.send(Heartbeat())  # the session stays open through it
            assert len(ref.feed(encode_message(Heartbeat(), seq))) == 1
    burst_s = time.monotonic() - t0
    raw.write(b"\x00")
    ref.feed(b"\x00")
    seq = raw.send(Hello())
    raw.wait(is_(HelloAck), timeout_s=60.0)
    tel = raw.telemetry_after(seq, timeout_s=5.0)
    assert tel.state == BoardState.DISARMED and tel.faults == 0
    # counted as the reference decoder counts them: the board lost no byte on the way
    assert tel.rx_errors - base.rx_errors == ref.stats.dropped
    print(f"256 KiB burst written in {burst_s:.2f} s; board counted {tel.rx_errors} errors")


# ---------------------------------------------------------------------- firmware, exact time


def test_firmware_watchdog_is_exactly_100ms_in_its_own_timestamps_under_icount() -> None:
    """With -icount the guest's clock is its instruction count: the board's own timestamps
    show the watchdog to the tick. Telemetry goes out every tick (5 ms), and a frame is dated
    the tick at which the board next reports (firmware/src/main.c), so the first report that
    shows the last TORQUE carries its date; the FAULT carries the tick the watchdog latched."""
    build = require_firmware()
    with QemuBoard(build / "sim.elf", icount_shift=3) as q:
        raw = Raw(q.link_path)
        try:
            raw.send(Hello())
            raw.send(ClearFault())
            raw.send(Arm())
            for _ in range(40):
                raw.send(Torque(0.2, 0.2))
                time.sleep(0.005)
            last = raw.seq - 1
            fault = raw.wait(lambda m: isinstance(m, FaultMsg), timeout_s=2.0)
            first = next(
                m for _, m in raw.got if isinstance(m, TelemetryMsg) and m.last_seq == last
            )
            assert first.tau_right_nm == pytest.approx(0.2, rel=1e-6)
            assert fault.new_fault == FaultBits.WATCHDOG
            assert fault.board_time_us - first.board_time_us == 100_000
        finally:
            raw.close()
