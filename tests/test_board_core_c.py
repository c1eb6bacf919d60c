"""The firmware's protocol core (firmware/src/wmr_board.c) on the host, on explicit time,
fed the same frames at the same instants as the Python emulated board: both must answer
with the same messages (HELLO_ACK's firmware version and board id aside). Runs wherever gcc
does; the same core runs on the emulated Cortex-M4 in tests/test_board_conformance.py."""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from pathlib import Path

import pytest

from wmrtrack.control.types import Torques, WheelSpeeds
from wmrtrack.drivers.protocol import (
    Arm,
    ClearFault,
    Disarm,
    FaultBits,
    FaultMsg,
    FrameDecoder,
    Heartbeat,
    Hello,
    HelloAck,
    Param,
    ParamGet,
    ParamSet,
    Torque,
    decode_message,
    encode_frame,
    encode_message,
)
from wmrtrack.drivers.sim.emulated_board import EmulatedBoard

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware"
GCC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(GCC is None, reason="gcc not installed: cannot build the core")

SHIM = r"""
#include "wmr_board.h"
size_t board_size(void) { return sizeof(wmr_board_t); }
float board_tau(const wmr_board_t *b, int left) { return left ? b->tau_left_nm : b->tau_right_nm; }
"""
SEND = ctypes.CFUNCTYPE(None, ctypes.POINTER(ctypes.c_uint8), ctypes.c_size_t)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    d = tmp_path_factory.mktemp("core")
    (d / "shim.c").write_text(SHIM)
    so = d / "core.so"
    flags = ["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC"]
    srcs = [FIRMWARE / "wmr_link.c", FIRMWARE / "src" / "wmr_board.c", d / "shim.c"]
    subprocess.run(
        [GCC, *flags, f"-I{FIRMWARE / 'src'}", "-o", str(so), *map(str, srcs)],
        check=True,
        capture_output=True,
    )
    lib = ctypes.CDLL(str(so))
    lib.board_size.restype = ctypes.c_size_t
    lib.board_tau.restype = ctypes.c_float
    lib.wmr_board_init.argtypes = [ctypes.c_void_p, SEND]
    lib.wmr_board_rx.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint32]
    lib.wmr_board_update.argtypes = [
        ctypes.c_void_p,
        ctypes.c_uint32,
        ctypes.c_float,
        ctypes.c_float,
    ]
    lib.board_tau.argtypes = [ctypes.c_void_p, ctypes.c_int]
    return lib


class CBoard:
    def __init__(self, lib) -> None:
        self.lib = lib
        self.mem = ctypes.create_string_buffer(lib.board_size())
        self.out = bytearray()
        self._send = SEND(lambda p, n: self.out.extend(ctypes.string_at(p, n)))
        lib.wmr_board_init(self.mem, self._send)

    def receive(self, data: bytes, t_s: float) -> bytes:
        for b in data:
            self.lib.wmr_board_rx(self.mem, b, round(t_s * 1e6))
        return self._take()

    def update(self, t_s: float) -> bytes:
        self.lib.wmr_board_update(self.mem, round(t_s * 1e6), 0.0, 0.0)
        return self._take()

    @property
    def tau(self) -> Torques:
        return Torques(self.lib.board_tau(self.mem, 0), self.lib.board_tau(self.mem, 1))

    def _take(self) -> bytes:
        out, self.out = bytes(self.out), bytearray()
        return out


class StillWheels:
    wheel_speeds = WheelSpeeds(0.0, 0.0)
    wheel_angles_rad = (0.0, 0.0)

    def apply_torque(self, tau: Torques) -> None:
        pass


def messages(data: bytes) -> list:
    out = []
    for f in FrameDecoder().feed(data):
        m = decode_message(f)
        out.append(("HELLO_ACK", m.protocol_version) if isinstance(m, HelloAck) else m)
    return out


# (time [s], bytes from the host): a session with every message type, faults and errors
def script() -> list[tuple[float, bytes]]:
    seq = iter(range(1000))

    def e(msg):
        return encode_message(msg, next(seq))

    steps = [
        (0.000, b"\x00" + e(Hello()) + e(Disarm())),
        (0.003, e(Arm())),  # RESET alone does not block
        (0.004, e(Torque(7.0, -0.5))),
        (0.050, e(ParamSet(Param.WATCHDOG_S, 0.2))),  # armed: NOT_DISARMED
        (0.090, e(Heartbeat())),  # does not feed the watchdog
        (0.300, e(ClearFault())),
        (0.301, e(ParamSet(Param.TORQUE_LIMIT_NM, 2.0)) + e(ParamGet(9))),
        (0.302, e(ParamSet(Param.TELEMETRY_RATE_HZ, 333.0))),
        (0.310, e(Arm()) + e(Torque(3.0, 1.0))),
        (0.320, e(Torque(math.nan, 0.0))),
        (0.330, e(Arm()) + encode_frame(0x20, 77, b"") + encode_frame(2, 78, b"x")),
        (0.340, b"\x12\x34\x00\x05\x01\x02\x03\x00" + e(ClearFault())),
        (0.350, e(Arm())),
    ]
    return steps


def run(board, until_s: float = 2.0, dt_s: float = 0.001) -> list:
    """Feed the script at its instants, update every dt (half a step off the script's and
    the telemetry's instants: the Python board's schedule is float seconds, where
    6 × 0.005 > 0.030), until the session has timed out."""
    out = bytearray()
    steps = script()
    t = 0.0005
    k = 0
    while t <= until_s + 1e-9:
        while k < len(steps) and steps[k][0] <= t + 1e-9:
            out += board.receive(steps[k][1], steps[k][0])
            k += 1
        out += board.update(t)
        t = round(t + dt_s, 6)
    return messages(bytes(out))


def test_the_c_core_answers_exactly_as_the_python_board(lib) -> None:
    c = run(CBoard(lib))
    py = run(EmulatedBoard(StillWheels()))
    assert len(c) > 300
    for i, (a, b) in enumerate(zip(c, py, strict=True)):
        assert a == b, f"message {i}: C {a} != Python {b}"


def test_the_watchdog_latches_at_exactly_100_ms_to_the_microsecond(lib) -> None:
    b = CBoard(lib)
    b.receive(encode_message(Hello(), 0) + encode_message(Arm(), 1), 0.010)
    b.receive(encode_message(Torque(0.5, 0.5), 2), 0.012345)
    assert [m for m in messages(b.update(0.112344)) if isinstance(m, FaultMsg)] == []
    assert b.tau == Torques(0.5, 0.5)
    faults = [m for m in messages(b.update(0.112345)) if isinstance(m, FaultMsg)]
    assert faults == [
        FaultMsg(112345, int(FaultBits.WATCHDOG | FaultBits.RESET), int(FaultBits.WATCHDOG))
    ]
    assert b.tau == Torques(0.0, 0.0)
