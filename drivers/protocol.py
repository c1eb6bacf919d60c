"""The STM32 link codec (docs/protocol.md): frames, CRC and messages. Pure: no I/O, no clock.

A frame on the wire is ``0x00 COBS(header | payload | crc) 0x00`` where the header is
``version u8, type u8, seq u16, length u8``, the CRC is CRC-16/CCITT-FALSE (poly 0x1021,
init 0xFFFF; ``binascii.crc_hqx``) over header and payload, and everything is little-endian.
The same codec in C lives in firmware/wmr_link.c; tests/data/protocol_vectors.json holds the
vectors both must reproduce.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from typing import ClassVar

from wmrtrack.drivers.cobs import CobsError, cobs_decode, cobs_encode

PROTOCOL_VERSION = 1
MAX_PAYLOAD = 48  # [bytes] the largest payload any message may carry
HEADER_LEN = 5
CRC_LEN = 2
MIN_FRAME_LEN = HEADER_LEN + CRC_LEN
MAX_FRAME_LEN = HEADER_LEN + MAX_PAYLOAD + CRC_LEN
# COBS adds one code byte per started 254-byte block; frames are shorter than one block
MAX_ENCODED_LEN = MAX_FRAME_LEN + 1
CRC_INIT = 0xFFFF

_HEADER = struct.Struct("<BBHB")
_CRC = struct.Struct("<H")


class ProtocolError(ValueError):
    """A frame or message that does not follow docs/protocol.md."""


def crc16(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value for b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, crc)


class MsgType(IntEnum):
    """Message type byte. Host → board below 0x80, board → host from 0x80."""

    HELLO = 0x01
    ARM = 0x02
    DISARM = 0x03
    CLEAR_FAULT = 0x04
    TORQUE = 0x05
    HEARTBEAT = 0x06
    PARAM_GET = 0x07
    PARAM_SET = 0x08
    HELLO_ACK = 0x81
    ACK = 0x82
    NACK = 0x83
    TELEMETRY = 0x84
    FAULT = 0x85
    PARAM_VALUE = 0x86


class BoardState(IntEnum):
    """The board's state machine (docs/protocol.md, "State machine")."""

    DISARMED = 0
    ARMED = 1
    FAULT = 2


class FaultBits(IntFlag):
    """Latched fault bits; only CLEAR_FAULT clears them."""

    NONE = 0
    WATCHDOG = 0x0001  # armed and no TORQUE for the watchdog time
    BAD_TORQUE = 0x0002  # a TORQUE carried NaN or ±Inf
    SESSION_LOST = 0x0004  # armed and no valid frame at all for the session timeout
    RESET = 0x0008  # the board has (re)started since the last CLEAR_FAULT; blocks nothing
    OVERCURRENT = 0x0100  # reserved for the real board's current sense
    UNDERVOLTAGE = 0x0200  # reserved for the real board's supply monitor


def fault_names(bits: int) -> str:
    """Human-readable fault bits: "none", or names joined by "|" (unknown bits in hex)."""
    names = [f.name for f in FaultBits if f and bits & f and f.name]
    rest = bits & ~sum(int(f) for f in FaultBits)
    if rest:
        names.append(f"0x{rest:04x}")
    return "|".join(names) or "none"


class NackReason(IntEnum):
    """Why the board refused a command."""

    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    FAULT_LATCHED = 3
    NOT_DISARMED = 4
    UNKNOWN_PARAM = 5
    BAD_VALUE = 6


class Param(IntEnum):
    """Board parameters reachable with PARAM_GET / PARAM_SET (values are f32, SI units)."""

    TORQUE_LIMIT_NM = 1
    WATCHDOG_S = 2
    TELEMETRY_RATE_HZ = 3
    SESSION_TIMEOUT_S = 4


@dataclass(frozen=True, slots=True)
class Frame:
    """A decoded, CRC-checked frame: the header fields and the raw payload."""

    version: int
    msg_type: int
    seq: int
    payload: bytes


def encode_frame(msg_type: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """The wire bytes of one frame: 0x00, the COBS-encoded frame, 0x00.

    The leading delimiter costs a byte and buys resynchronisation: whatever noise preceded
    the frame ends at it, so line noise can cost at most the frames it overlaps.
    """
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = _HEADER.pack(version, msg_type, seq & 0xFFFF, len(payload)) + payload
    return b"\x00" + cobs_encode(body + _CRC.pack(crc16(body))) + b"\x00"


def parse_frame(block: bytes) -> Frame:
    """Decode one COBS block (delimiter removed) into a Frame.

    Raises
    ------
    ProtocolError
        With ``.reason`` one of "cobs", "length", "crc", "version".
    """
    try:
        raw = cobs_decode(block)
    except CobsError as exc:
        raise _Rejected("cobs", str(exc)) from None
    n = len(raw)
    if n < MIN_FRAME_LEN or n > MAX_FRAME_LEN or raw[4] != n - MIN_FRAME_LEN:
        raise _Rejected("length", f"frame of {n} bytes does not match its length field")
    if crc16(raw[:-CRC_LEN]) != _CRC.unpack_from(raw, n - CRC_LEN)[0]:
        raise _Rejected("crc", "CRC mismatch")
    version, msg_type, seq, _ = _HEADER.unpack_from(raw)
    if version != PROTOCOL_VERSION:
        raise _Rejected(
            "version", f"protocol version {version}, expected {PROTOCOL_VERSION}", version
        )
    return Frame(version, msg_type, seq, raw[HEADER_LEN:-CRC_LEN])


class _Rejected(ProtocolError):
    def __init__(self, reason: str, message: str, value: int | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.value = value  # the offending field's value, where there is one


@dataclass
class DecoderStats:
    """What the stream decoder has seen; every rejected frame is counted once."""

    frames: int = 0
    bad_cobs: int = 0
    bad_length: int = 0
    bad_crc: int = 0
    bad_version: int = 0
    overflow: int = 0  # blocks longer than any valid frame, discarded up to the next 0x00
    # the header version of the last frame dropped for its version: a peer speaking another
    # protocol shows up here, which tells "wrong version" from "nobody there"
    last_bad_version: int | None = None

    @property
    def dropped(self) -> int:
        return self.bad_cobs + self.bad_length + self.bad_crc + self.bad_version + self.overflow


class FrameDecoder:
    """Splits an arbitrary chunked byte stream into valid frames.

    Bytes are collected up to the next 0x00; a block longer than ``MAX_ENCODED_LEN`` is
    discarded as it arrives (memory stays bounded whatever the peer sends) and the decoder
    resynchronises at the following delimiter. Empty blocks (runs of 0x00) are idle fill.
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._pending = bytearray()
        self._discarding = False

    def feed(self, data: bytes) -> list[Frame]:
        """Consume ``data`` and return the frames it completed, in order."""
        parts = data.split(b"\x00")
        frames: list[Frame] = []
        for part in parts[:-1]:
            if self._discarding:
                self._discarding = False
            else:
                block = bytes(self._pending + part) if self._pending else part
                if len(block) > MAX_ENCODED_LEN:
                    self.stats.overflow += 1
                elif block:
                    frame = self._accept(block)
                    if frame is not None:
                        frames.append(frame)
            self._pending.clear()
        tail = parts[-1]
        if tail and not self._discarding:
            self._pending += tail
            if len(self._pending) > MAX_ENCODED_LEN:
                self.stats.overflow += 1
                self._pending.clear()
                self._discarding = True
        return frames

    @property
    def buffered(self) -> int:
        """Bytes held while waiting for a delimiter (never more than MAX_ENCODED_LEN)."""
        return len(self._pending)

    def _accept(self, block: bytes) -> Frame | None:
        try:
            frame = parse_frame(block)
        except _Rejected as exc:
            name = "bad_" + exc.reason
            setattr(self.stats, name, getattr(self.stats, name) + 1)
            if exc.reason == "version":
                self.stats.last_bad_version = exc.value
            return None
        self.stats.frames += 1
        return frame


# ----------------------------------------------------------------------------- messages

_REGISTRY: dict[int, type] = {}


def _message(cls: type) -> type:
    """Register a message dataclass under its TYPE and remember its field order."""
    cls._FIELDS = tuple(f.name for f in fields(cls))
    _REGISTRY[int(cls.TYPE)] = cls
    return cls


class _Message:
    TYPE: ClassVar[MsgType]
    FORMAT: ClassVar[struct.Struct]
    _FIELDS: ClassVar[tuple[str, ...]]

    def payload(self) -> bytes:
        return self.FORMAT.pack(*[getattr(self, name) for name in self._FIELDS])

    def invalid(self) -> str:
        """Why a decoded field holds a value the protocol does not define ("" if none)."""
        return ""


@_message
@dataclass(frozen=True)
class Hello(_Message):
    """Host → board: open a session; the board answers HELLO_ACK and disarms."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<B")
    protocol_version: int = PROTOCOL_VERSION


@_message
@dataclass(frozen=True)
class Arm(_Message):
    TYPE: ClassVar[MsgType] = MsgType.ARM
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")


@_message
@dataclass(frozen=True)
class Disarm(_Message):
    TYPE: ClassVar[MsgType] = MsgType.DISARM
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")


@_message
@dataclass(frozen=True)
class ClearFault(_Message):
    TYPE: ClassVar[MsgType] = MsgType.CLEAR_FAULT
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")


@_message
@dataclass(frozen=True)
class Torque(_Message):
    """Host → board: wheel torques [N·m], positive driving forward; feeds the watchdog."""

    TYPE: ClassVar[MsgType] = MsgType.TORQUE
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<ff")
    right_nm: float
    left_nm: float


@_message
@dataclass(frozen=True)
class Heartbeat(_Message):
    """Host → board: keeps the session (telemetry flowing), never the torque."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")


@_message
@dataclass(frozen=True)
class ParamGet(_Message):
    TYPE: ClassVar[MsgType] = MsgType.PARAM_GET
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<B")
    param: int


@_message
@dataclass(frozen=True)
class ParamSet(_Message):
    TYPE: ClassVar[MsgType] = MsgType.PARAM_SET
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<Bf")
    param: int
    value: float


@_message
@dataclass(frozen=True)
class HelloAck(_Message):
    """Board → host: protocol and firmware versions and a board identifier."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO_ACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BBBBI")
    protocol_version: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    board_id: int


@_message
@dataclass(frozen=True)
class Ack(_Message):
    """Board → host: the command with this sequence number and type was carried out."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<HB")
    seq: int
    msg_type: int


@_message
@dataclass(frozen=True)
class Nack(_Message):
    TYPE: ClassVar[MsgType] = MsgType.NACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<HBB")
    seq: int
    msg_type: int
    reason: int


@_message
@dataclass(frozen=True)
class TelemetryMsg(_Message):
    """Board → host at the telemetry rate while a session is open.

    ``board_time_us`` wraps at 2³² µs (≈71.6 min); ``tau_*`` are the torques being applied
    (after clamping, zero unless armed); ``last_seq`` is the sequence number of the last valid
    host frame processed; ``rx_errors`` counts frames the board dropped.
    """

    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<IffffBHHI")
    board_time_us: int
    right_radps: float
    left_radps: float
    tau_right_nm: float
    tau_left_nm: float
    state: int
    faults: int
    last_seq: int
    rx_errors: int

    def invalid(self) -> str:
        # an undefined state says nothing about whether the motors may be driving: the
        # frame cannot be believed in any of its fields
        if self.state not in _BOARD_STATES:
            return f"unknown board state {self.state}"
        return ""


_BOARD_STATES = frozenset(int(s) for s in BoardState)


@_message
@dataclass(frozen=True)
class FaultMsg(_Message):
    """Board → host once, when a fault is latched."""

    TYPE: ClassVar[MsgType] = MsgType.FAULT
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<IHH")
    board_time_us: int
    faults: int
    new_fault: int


@_message
@dataclass(frozen=True)
class ParamValue(_Message):
    """Board → host: answer to PARAM_GET and PARAM_SET (the value now in force)."""

    TYPE: ClassVar[MsgType] = MsgType.PARAM_VALUE
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<Bf")
    param: int
    value: float


Message = (
    Hello
    | Arm
    | Disarm
    | ClearFault
    | Torque
    | Heartbeat
    | ParamGet
    | ParamSet
    | HelloAck
    | Ack
    | Nack
    | TelemetryMsg
    | FaultMsg
    | ParamValue
)


def encode_message(msg: Message, seq: int) -> bytes:
    """The wire bytes (COBS, delimiter included) of ``msg`` with sequence number ``seq``."""
    return encode_frame(msg.TYPE, seq, msg.payload())


def decode_message(frame: Frame) -> Message:
    """The message a valid frame carries.

    Raises
    ------
    ProtocolError
        ``.reason`` "type" for an unknown type, "length" for a payload of the wrong size,
        "value" for a field outside the values the protocol defines (a TELEMETRY state
        byte other than 0, 1, 2).
    """
    cls = _REGISTRY.get(frame.msg_type)
    if cls is None:
        raise _Rejected("type", f"unknown message type 0x{frame.msg_type:02x}")
    if len(frame.payload) != cls.FORMAT.size:
        raise _Rejected(
            "length", f"{cls.__name__} payload is {len(frame.payload)} bytes, not {cls.FORMAT.size}"
        )
    msg = cls(*cls.FORMAT.unpack(frame.payload))
    problem = msg.invalid()
    if problem:
        raise _Rejected("value", f"{cls.__name__}: {problem}")
    return msg


def seq_newer(a: int, b: int) -> bool:
    """True when 16-bit sequence number ``a`` is at or after ``b`` (within half the range)."""
    return ((a - b) & 0xFFFF) < 0x8000
