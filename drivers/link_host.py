"""The host side of the STM32 link, independent of the transport.

``LinkHost`` turns MotorLink calls into frames handed to a ``write`` callable and digests
the bytes ``feed`` gives it back. It reads time only from the injected ``clock`` (seconds),
so the serial driver runs it on wall time and the simulator on simulated time. It is the one
place that decides whether a torque may go out: port up, arm() asked for and not revoked by
the board, and fresh telemetry (default younger than 50 ms).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from wmrtrack.drivers.interfaces import Telemetry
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
    MsgType,
    Nack,
    NackReason,
    ParamGet,
    ParamSet,
    ParamValue,
    ProtocolError,
    TelemetryMsg,
    Torque,
    decode_message,
    encode_message,
    fault_names,
    seq_newer,
)


@dataclass(frozen=True)
class HostConfig:
    stale_after_s: float = 0.05  # [s] no torque goes out on telemetry older than this
    heartbeat_period_s: float = 0.1  # [s] a HEARTBEAT when nothing else was sent this long
    rtt_window: int = 1000  # RTT samples kept for the percentiles
    rate_window_s: float = 1.0  # [s] telemetry rate is measured over this window


@dataclass(frozen=True)
class LinkHealth:
    """A snapshot of the link, for the app's health checks and for humans.

    ``refusal`` is empty when a torque sent now would go out, else the reason it would not.
    RTT is from sending a frame to the first telemetry echoing its sequence number, so it
    includes up to one telemetry period of waiting on the board.
    """

    connected: bool
    armed: bool
    board_state: BoardState | None
    faults: FaultBits
    telemetry_age_s: float | None
    telemetry_rate_hz: float
    rtt_last_s: float | None
    rtt_p50_s: float | None
    rtt_p99_s: float | None
    frames_tx: int
    frames_rx: int
    bad_frames: int  # frames from the board this host dropped (CRC, COBS, length, ...)
    lost_frames: int  # gaps in the board's sequence numbers
    board_rx_errors: int  # frames the board says it dropped
    torque_refused: int  # send_torque calls that did not go out
    reconnects: int
    # times the board's RESET bit came back after this host saw it clear: board restarts
    # (docs/protocol.md, "Reset report")
    board_resets: int
    refusal: str
    disconnect_reason: str
    versions: HelloAck | None


def percentile(sorted_values: list[float], q: float) -> float:
    """Nearest-rank percentile of an already sorted, non-empty list (q in [0, 100])."""
    k = max(0, min(len(sorted_values) - 1, math.ceil(q / 100.0 * len(sorted_values)) - 1))
    return sorted_values[k]


class LinkHost:
    """MotorLink over any byte transport. Thread-safe: a reader thread may ``feed`` while
    the control thread sends."""

    def __init__(
        self,
        write: Callable[[bytes], None],
        clock: Callable[[], float],
        config: HostConfig | None = None,
    ) -> None:
        self.config = config or HostConfig()
        self._write = write
        self._clock = clock
        self._lock = threading.RLock()
        self.connected = False
        self.reconnects = -1  # the first connect() is not a reconnect
        self.disconnect_reason = "never connected"
        self.versions: HelloAck | None = None
        # set when the board's HELLO_ACK names another protocol: nothing is armed or sent
        # to a board whose messages this host cannot be sure to read as it meant them
        self.version_refusal = ""
        self.params: dict[int, float] = {}
        self.last_nack: Nack | None = None
        self.frames_tx = 0
        self.torque_refused = 0
        self._tx_seq = 0
        self._tx_time = [math.nan] * 0x10000  # send time by sequence number, for the RTT
        # the same, kept after the first echo: a report's command age (Telemetry)
        self._tx_sent = [math.nan] * 0x10000
        self._rtts: deque[float] = deque(maxlen=self.config.rtt_window)
        self._arrivals: deque[float] = deque(maxlen=4096)
        # the board's clock outlives a session (a replugged cable does not reset it), so its
        # unwrapping does too; a board that did reset shows up as a step backwards
        self._board_us_raw: int | None = None  # the last raw 32-bit board time
        self._board_us = 0  # the same, unwrapped
        # the RESET bit has been seen clear since it was last seen set (also board-lifetime)
        self._reset_seen_clear = False
        self.board_resets = 0
        self._reset_session()

    def _reset_session(self) -> None:
        self.decoder = FrameDecoder()
        self.malformed = 0
        self.lost_frames = 0
        self._rx_seq: int | None = None
        self._latest: TelemetryMsg | None = None
        self._telemetry: Telemetry | None = None
        self._want_armed = False
        self._arm_seq = 0
        self._revoked = ""  # why the board took arming away, until the next arm()
        self._last_tx_s = -math.inf

    # ------------------------------------------------------------------ transport events

    def connect(self) -> None:
        """The port is (re)opened: start a fresh session, disarmed, and say hello."""
        with self._lock:
            self._reset_session()
            self._arrivals.clear()
            self.connected = True
            self.reconnects += 1
            self.disconnect_reason = ""
            # a lone 0x00 ends whatever half frame the board may hold from a previous host
            self._write_raw(b"\x00")
            self._send(Hello())
            self._send(Disarm())

    def disconnect(self, reason: str) -> None:
        """The port went away: nothing can be sent, and arming does not survive it."""
        with self._lock:
            if self.connected:
                self.disconnect_reason = reason
            self.connected = False
            self._want_armed = False

    def feed(self, data: bytes) -> None:
        """Bytes received from the board."""
        with self._lock:
            now = self._clock()
            for frame in self.decoder.feed(data):
                self._track_seq(frame.seq)
                try:
                    msg = decode_message(frame)
                except ProtocolError:
                    self.malformed += 1
                    continue
                self._on_message(msg, now)

    def tick(self) -> None:
        """Periodic duties (call every few ms): the heartbeat that keeps the session."""
        with self._lock:
            if self.connected and self._clock() - self._last_tx_s >= self.config.heartbeat_period_s:
                self._send(Heartbeat())

    # ------------------------------------------------------------------ MotorLink

    def arm(self) -> None:
        """Ask the board to arm. After a fault the board refuses until clear_fault().

        A board that speaks another protocol version is never armed.
        """
        with self._lock:
            if self.version_refusal:
                return
            self._revoked = ""
            seq = self._send(Arm())
            if seq is not None:
                self._want_armed = True
                self._arm_seq = seq

    def disarm(self) -> None:
        with self._lock:
            self._want_armed = False
            self._send(Disarm())

    def clear_fault(self) -> None:
        """Clear the board's latched faults; the board is then disarmed, not armed."""
        with self._lock:
            self._send(ClearFault())

    def hello(self) -> None:
        with self._lock:
            self._send(Hello())

    def heartbeat(self) -> None:
        """Keep the session (and get an RTT sample) without touching the torque."""
        with self._lock:
            self._send(Heartbeat())

    def param_get(self, param: int) -> None:
        """Ask for a parameter; the answer lands in ``params[param]``."""
        with self._lock:
            self._send(ParamGet(int(param)))

    def param_set(self, param: int, value: float) -> None:
        with self._lock:
            self._send(ParamSet(int(param), float(value)))

    def send_torque(self, tau_r_nm: float, tau_l_nm: float) -> bool:
        """Send wheel torques [N·m] if it is safe to; returns whether they went out.

        Non-finite values become 0 here (the board would latch a fault on them).
        """
        with self._lock:
            if self._refusal(self._clock()):
                self.torque_refused += 1
                return False
            right = tau_r_nm if math.isfinite(tau_r_nm) else 0.0
            left = tau_l_nm if math.isfinite(tau_l_nm) else 0.0
            return self._send(Torque(right, left)) is not None

    def telemetry(self) -> Telemetry | None:
        with self._lock:
            return self._telemetry

    def board_telemetry(self) -> TelemetryMsg | None:
        """The latest raw TELEMETRY message (with state and applied torques)."""
        with self._lock:
            return self._latest

    def stop(self) -> None:
        """Zero torque and disarm; safe at any time, also with the port gone."""
        with self._lock:
            if self.connected and self._want_armed:
                self._send(Torque(0.0, 0.0))
            self._want_armed = False
            if self.connected:
                self._send(Disarm())

    def health(self) -> LinkHealth:
        with self._lock:
            now = self._clock()
            latest = self._latest
            rtts = sorted(self._rtts)
            return LinkHealth(
                connected=self.connected,
                armed=self._want_armed
                and latest is not None
                and latest.state == BoardState.ARMED
                and seq_newer(latest.last_seq, self._arm_seq),
                board_state=BoardState(latest.state) if latest else None,
                faults=FaultBits(latest.faults) if latest else FaultBits.NONE,
                telemetry_age_s=(now - self._telemetry.received_t_s) if self._telemetry else None,
                telemetry_rate_hz=self._rate_hz(now),
                rtt_last_s=self._rtts[-1] if self._rtts else None,
                rtt_p50_s=percentile(rtts, 50) if rtts else None,
                rtt_p99_s=percentile(rtts, 99) if rtts else None,
                frames_tx=self.frames_tx,
                frames_rx=self.decoder.stats.frames,
                bad_frames=self.decoder.stats.dropped + self.malformed,
                lost_frames=self.lost_frames,
                board_rx_errors=latest.rx_errors if latest else 0,
                torque_refused=self.torque_refused,
                reconnects=max(0, self.reconnects),
                board_resets=self.board_resets,
                refusal=self._refusal(now),
                disconnect_reason=self.disconnect_reason,
                versions=self.versions,
            )

    def rtt_samples(self) -> list[float]:
        with self._lock:
            return list(self._rtts)

    # ------------------------------------------------------------------ internals

    def _refusal(self, now: float) -> str:
        if not self.connected:
            return f"port not connected ({self.disconnect_reason})"
        if self.version_refusal:
            return self.version_refusal
        if not self._want_armed:
            latest = self._latest
            if not self._revoked and latest is not None and latest.state == BoardState.FAULT:
                return f"board in FAULT ({fault_names(latest.faults)}): clear_fault() then arm()"
            return self._revoked or "not armed (call arm())"
        if self._telemetry is None:
            return "no telemetry received yet"
        age_s = now - self._telemetry.received_t_s
        if age_s > self.config.stale_after_s:
            return (
                f"telemetry is stale: {age_s * 1e3:.0f} ms old "
                f"(limit {self.config.stale_after_s * 1e3:.0f} ms)"
            )
        return ""

    def _on_message(self, msg: Message, now: float) -> None:
        if isinstance(msg, TelemetryMsg):
            self._on_telemetry(msg, now)
        elif isinstance(msg, HelloAck):
            self.versions = msg
            self.version_refusal = (
                ""
                if msg.protocol_version == PROTOCOL_VERSION
                else f"the board speaks protocol version {msg.protocol_version}, "
                f"this host version {PROTOCOL_VERSION}"
            )
            if self.version_refusal:
                self._want_armed = False
        elif isinstance(msg, ParamValue):
            self.params[msg.param] = msg.value
        elif isinstance(msg, Nack):
            self.last_nack = msg
            if msg.msg_type == MsgType.ARM and self._want_armed:
                self._revoke(f"board refused ARM: {_nack_name(msg.reason)}; clear_fault() first")
        elif isinstance(msg, FaultMsg):
            self._revoke(f"board fault {fault_names(msg.faults)}; clear_fault() then arm()")
        elif isinstance(msg, Ack):
            pass  # state is confirmed by telemetry, which also carries the applied command

    def _on_telemetry(self, msg: TelemetryMsg, now: float) -> None:
        # Unwrap the 32-bit µs counter by the signed step from the last sample: a wrap
        # (0xFFFFFFxx → 0x000000xx) is a small step forward, and a step backwards stays
        # one, for the loop's plausibility check to see (docs/protocol.md, section 5).
        if self._board_us_raw is None:
            self._board_us = msg.board_time_us
        else:
            step = ((msg.board_time_us - self._board_us_raw + 0x80000000) & 0xFFFFFFFF) - 0x80000000
            self._board_us += step
        self._board_us_raw = msg.board_time_us
        sent_at = self._tx_sent[msg.last_seq]  # NaN until that frame was sent
        sent_s = self._tx_time[msg.last_seq]
        if sent_s == sent_s:  # not NaN: first echo of that frame
            self._rtts.append(now - sent_s)
            self._tx_time[msg.last_seq] = math.nan
        self._arrivals.append(now)
        self._latest = msg
        if msg.faults & FaultBits.RESET:
            if self._reset_seen_clear:  # cleared once, set again: the board restarted
                self.board_resets += 1
                self._revoke("the board restarted (RESET reported); clear_fault() then arm()")
            self._reset_seen_clear = False
        else:
            self._reset_seen_clear = True
        # the board has seen our ARM (or later) and is still not armed: it took arming away
        if (
            self._want_armed
            and msg.state != BoardState.ARMED
            and seq_newer(msg.last_seq, self._arm_seq)
        ):
            self._revoke(f"board is {BoardState(msg.state).name} ({fault_names(msg.faults)})")
        self._telemetry = Telemetry(
            board_t_s=self._board_us * 1e-6,
            received_t_s=now,
            right_radps=msg.right_radps,
            left_radps=msg.left_radps,
            armed=msg.state == BoardState.ARMED,
            faults=msg.faults,
            last_command_seq=msg.last_seq,
            rx_errors=msg.rx_errors,
            command_age_s=now - sent_at,
            command_sent_t_s=sent_at,
        )

    def _revoke(self, reason: str) -> None:
        if self._want_armed:
            self._want_armed = False
            self._revoked = reason

    def _track_seq(self, seq: int) -> None:
        if self._rx_seq is not None:
            gap = (seq - self._rx_seq - 1) & 0xFFFF
            if gap < 0x8000:
                self.lost_frames += gap
        self._rx_seq = seq

    def _rate_hz(self, now: float) -> float:
        window = [t for t in self._arrivals if t >= now - self.config.rate_window_s]
        if len(window) < 2 or window[-1] <= window[0]:
            return 0.0
        return (len(window) - 1) / (window[-1] - window[0])

    def _send(self, msg: Message) -> int | None:
        """Write one message; returns its sequence number, or None if the port is down."""
        if not self.connected:
            return None
        seq = self._tx_seq
        if not self._write_raw(encode_message(msg, seq)):
            return None
        self._tx_seq = (seq + 1) & 0xFFFF
        now = self._clock()
        self._tx_time[seq] = now
        self._tx_sent[seq] = now
        self._last_tx_s = now
        self.frames_tx += 1
        return seq

    def _write_raw(self, data: bytes) -> bool:
        try:
            self._write(data)
        except OSError as exc:  # pyserial's SerialException is an OSError too
            self.disconnect(f"write failed: {exc}")
            return False
        return True


class HostLinkMixin:
    """MotorLink by delegation to ``self.host`` (a LinkHost): what the serial link and the
    simulator's link share; each supplies its own transport and clock."""

    host: LinkHost

    def arm(self) -> None:
        self.host.arm()

    def disarm(self) -> None:
        self.host.disarm()

    def clear_fault(self) -> None:
        self.host.clear_fault()

    def send_torque(self, tau_r_nm: float, tau_l_nm: float) -> bool:
        return self.host.send_torque(tau_r_nm, tau_l_nm)

    def telemetry(self) -> Telemetry | None:
        return self.host.telemetry()

    def stop(self) -> None:
        self.host.stop()

    def health(self) -> LinkHealth:
        return self.host.health()


def _nack_name(reason: int) -> str:
    try:
        return NackReason(reason).name
    except ValueError:
        return f"reason {reason}"
