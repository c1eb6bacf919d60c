"""The motor board's firmware behaviour in Python (docs/protocol.md, "State machine").

It speaks the real codec, keeps the watchdog, clamps torques and streams telemetry at its
rate, and drives whatever it is wired to (the simulated RobotPlant, in practice). Time comes
in as an argument to every call, so the same object runs on wall time behind a pty
(drivers/board_pty.py) and on simulated time behind an in-memory pipe (drivers/sim/sim_link.py).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Protocol

from wmrtrack.control.types import Torques, WheelSpeeds
from wmrtrack.drivers.protocol import (
    PROTOCOL_VERSION,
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
    ProtocolError,
    TelemetryMsg,
    Torque,
    decode_message,
    encode_message,
)
from wmrtrack.drivers.sim.encoders import EncoderReadout


@dataclass(frozen=True)
class BoardConfig:
    """Power-on parameters of the board (PARAM_SET changes the live copies)."""

    torque_limit_nm: float = 5.0  # [N·m] per wheel; commands are clamped to ±this
    watchdog_s: float = 0.1  # [s] armed with no TORQUE for this long → fault
    telemetry_rate_hz: float = 200.0  # [Hz]
    session_timeout_s: float = 1.0  # [s] no valid frame for this long → telemetry stops
    hardware_torque_max_nm: float = 10.0  # [N·m] PARAM_SET may not raise the limit above this
    firmware_version: tuple[int, int, int] = (0, 1, 0)
    board_id: int = 0x574D5201
    # 0: report the wheels' speeds as they are; N: count N edges a revolution and report
    # counts per telemetry period, as a real board does (wheels need ``wheel_angles_rad``)
    encoder_counts_per_rev: int = 0
    # the reset report (docs/protocol.md, section 4): a board that has just started says so
    # with the latched RESET bit until CLEAR_FAULT
    report_reset: bool = True


# PARAM_SET ranges (inclusive); outside them the board answers NACK BAD_VALUE
_PARAM_RANGES = {
    Param.WATCHDOG_S: (0.01, 1.0),
    Param.TELEMETRY_RATE_HZ: (1.0, 1000.0),
    Param.SESSION_TIMEOUT_S: (0.1, 10.0),
}


class Wheels(Protocol):
    """What the board's motor driver and encoders are connected to (RobotPlant fits)."""

    def apply_torque(self, tau: Torques) -> None: ...

    @property
    def wheel_speeds(self) -> WheelSpeeds: ...

    @property
    def wheel_angles_rad(self) -> tuple[float, float]: ...


class EmulatedBoard:
    """Board firmware: ``receive`` bytes from the host, ``update`` on the board's clock.

    Both return the bytes the board transmits in answer. ``next_deadline_s`` says when
    ``update`` next has something to do (telemetry due, watchdog or session expiry), so a
    simulator can jump from event to event instead of polling.
    """

    def __init__(
        self,
        wheels: Wheels,
        config: BoardConfig | None = None,
        t_s: float = 0.0,
        seed: int = 0,
        telemetry_noise_radps: float = 0.0,
    ) -> None:
        self.config = config or BoardConfig()
        self.wheels = wheels
        self.state = BoardState.DISARMED
        self.faults = FaultBits.RESET if self.config.report_reset else FaultBits.NONE
        self.tau = Torques(0.0, 0.0)
        self.params = {
            Param.TORQUE_LIMIT_NM: self.config.torque_limit_nm,
            Param.WATCHDOG_S: self.config.watchdog_s,
            Param.TELEMETRY_RATE_HZ: self.config.telemetry_rate_hz,
            Param.SESSION_TIMEOUT_S: self.config.session_timeout_s,
        }
        self.decoder = FrameDecoder()
        self.malformed = 0  # valid frames whose message was unknown or the wrong size
        self.torque_ignored = 0  # TORQUE frames received while not armed
        self.arms = 0  # ARM commands that armed it (a test's "was it ever armed?")
        self.torques_applied = 0  # TORQUE frames acted on (armed)
        self.last_seq = 0
        self.session_open = False
        self._t0_s = t_s
        self._tx_seq = 0
        self._rng = random.Random(seed)
        self._noise = telemetry_noise_radps
        self._watchdog_deadline_s = math.inf
        self._session_deadline_s = math.inf
        self._telemetry_due_s = math.inf
        n = self.config.encoder_counts_per_rev
        self._encoders = EncoderReadout(n) if n > 0 else None
        self.wheels.apply_torque(self.tau)

    # ------------------------------------------------------------------ inputs

    def receive(self, data: bytes, t_s: float) -> bytes:
        """Process bytes from the host at board time ``t_s``; returns the replies."""
        out = bytearray()
        for frame in self.decoder.feed(data):
            self.last_seq = frame.seq
            self._session_deadline_s = t_s + self.params[Param.SESSION_TIMEOUT_S]
            if not self.session_open:
                self.session_open = True
                self._telemetry_due_s = t_s
            try:
                msg = decode_message(frame)
            except ProtocolError as exc:
                self.malformed += 1
                reason = (
                    NackReason.UNKNOWN_TYPE
                    if getattr(exc, "reason", "") == "type"
                    else NackReason.BAD_LENGTH
                )
                out += self._send(Nack(frame.seq, frame.msg_type, reason))
                continue
            out += self._handle(msg, frame.seq, t_s)
        return bytes(out)

    def update(self, t_s: float) -> bytes:
        """Run the board's timers up to ``t_s``; returns telemetry or FAULT frames due."""
        out = b""
        if self.state is BoardState.ARMED and t_s >= self._watchdog_deadline_s:
            out += self._latch(FaultBits.WATCHDOG, t_s)
        if self.session_open and t_s >= self._session_deadline_s:
            self.session_open = False
            self._telemetry_due_s = math.inf
            if self.state is BoardState.ARMED:
                out += self._latch(FaultBits.SESSION_LOST, t_s)
        if t_s >= self._telemetry_due_s:
            out += self._send(self._telemetry(t_s))
            period_s = 1.0 / self.params[Param.TELEMETRY_RATE_HZ]
            self._telemetry_due_s += period_s
            if self._telemetry_due_s <= t_s:  # fell behind (slow host machine): no burst
                self._telemetry_due_s = t_s + period_s
        return out

    def next_deadline_s(self) -> float:
        """The earliest board time at which ``update`` has work to do."""
        watchdog = self._watchdog_deadline_s if self.state is BoardState.ARMED else math.inf
        session = self._session_deadline_s if self.session_open else math.inf
        return min(watchdog, session, self._telemetry_due_s)

    @property
    def rx_errors(self) -> int:
        """Frames dropped by the decoder plus valid frames carrying a malformed message."""
        return self.decoder.stats.dropped + self.malformed

    # ------------------------------------------------------------------ state machine

    def _handle(self, msg: Message, seq: int, t_s: float) -> bytes:
        if isinstance(msg, Torque):
            return self._on_torque(msg, t_s)
        if isinstance(msg, Heartbeat):
            return b""  # it kept the session above; it must not feed the watchdog
        if isinstance(msg, Hello):
            # a (re)connected host has no torque intent yet: never stay armed across it
            if self.state is BoardState.ARMED:
                self._set_torque(Torques(0.0, 0.0))
                self.state = BoardState.DISARMED
            major, minor, patch = self.config.firmware_version
            return self._send(HelloAck(PROTOCOL_VERSION, major, minor, patch, self.config.board_id))
        if isinstance(msg, Arm):
            if self.state is BoardState.FAULT:
                return self._send(Nack(seq, msg.TYPE, NackReason.FAULT_LATCHED))
            self.state = BoardState.ARMED
            self.arms += 1
            self._watchdog_deadline_s = t_s + self.params[Param.WATCHDOG_S]
            return self._send(Ack(seq, msg.TYPE))
        if isinstance(msg, Disarm):
            if self.state is BoardState.ARMED:
                self._set_torque(Torques(0.0, 0.0))
                self.state = BoardState.DISARMED
            return self._send(Ack(seq, msg.TYPE))
        if isinstance(msg, ClearFault):
            if self.state is BoardState.FAULT:
                self.state = BoardState.DISARMED
            self.faults = FaultBits.NONE
            return self._send(Ack(seq, msg.TYPE))
        if isinstance(msg, ParamGet):
            return self._on_param(seq, msg, None)
        if isinstance(msg, ParamSet):
            return self._on_param(seq, msg, msg.value)
        # a board → host message sent to the board
        return self._send(Nack(seq, msg.TYPE, NackReason.UNKNOWN_TYPE))

    def _on_torque(self, msg: Torque, t_s: float) -> bytes:
        if self.state is not BoardState.ARMED:
            self.torque_ignored += 1
            return b""
        if not (math.isfinite(msg.right_nm) and math.isfinite(msg.left_nm)):
            # a host that sends NaN has lost track of something: stop, and make it say so
            return self._latch(FaultBits.BAD_TORQUE, t_s)
        self.torques_applied += 1
        lim = self.params[Param.TORQUE_LIMIT_NM]
        self._set_torque(
            Torques(max(-lim, min(lim, msg.right_nm)), max(-lim, min(lim, msg.left_nm)))
        )
        self._watchdog_deadline_s = t_s + self.params[Param.WATCHDOG_S]
        return b""

    def _on_param(self, seq: int, msg: ParamGet | ParamSet, value: float | None) -> bytes:
        try:
            param = Param(msg.param)
        except ValueError:
            return self._send(Nack(seq, msg.TYPE, NackReason.UNKNOWN_PARAM))
        if value is not None:
            if self.state is BoardState.ARMED:
                return self._send(Nack(seq, msg.TYPE, NackReason.NOT_DISARMED))
            if param is Param.TORQUE_LIMIT_NM:
                lo, hi = 0.0, self.config.hardware_torque_max_nm
                ok = math.isfinite(value) and lo < value <= hi
            else:
                lo, hi = _PARAM_RANGES[param]
                ok = math.isfinite(value) and lo <= value <= hi
            if not ok:
                return self._send(Nack(seq, msg.TYPE, NackReason.BAD_VALUE))
            self.params[param] = value
        return self._send(ParamValue(param, self.params[param]))

    def _latch(self, fault: FaultBits, t_s: float) -> bytes:
        self._set_torque(Torques(0.0, 0.0))
        self.state = BoardState.FAULT
        self.faults |= fault
        return self._send(FaultMsg(self._board_time_us(t_s), int(self.faults), int(fault)))

    def _set_torque(self, tau: Torques) -> None:
        if tau != self.tau:
            self.tau = tau
            self.wheels.apply_torque(tau)

    # ------------------------------------------------------------------ outputs

    def _telemetry(self, t_s: float) -> TelemetryMsg:
        if self._encoders is not None:
            # A real board samples its encoders on its timer's tick; this one samples when its
            # thread runs, and a report 4.9 ms late is followed by one 0.1 ms later, where a
            # single count reads as 60 rad/s (a telemetry_implausible stop seen with both
            # cores busy). Over at least half a period the count is as good as a board's.
            period_s = 1.0 / self.params[Param.TELEMETRY_RATE_HZ]
            w = self._encoders.read(self.wheels.wheel_angles_rad, t_s, 0.5 * period_s)
        else:
            w = self.wheels.wheel_speeds
        right, left = w.right_radps, w.left_radps
        if self._noise > 0.0:
            right += self._rng.gauss(0.0, self._noise)
            left += self._rng.gauss(0.0, self._noise)
        return TelemetryMsg(
            self._board_time_us(t_s),
            right,
            left,
            self.tau.right_nm,
            self.tau.left_nm,
            int(self.state),
            int(self.faults),
            self.last_seq,
            min(self.rx_errors, 0xFFFFFFFF),
        )

    def _board_time_us(self, t_s: float) -> int:
        return round((t_s - self._t0_s) * 1e6) & 0xFFFFFFFF

    def _send(self, msg: Message) -> bytes:
        wire = encode_message(msg, self._tx_seq)
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        return wire
