"""The STM32 link over a real serial port (pyserial): MotorLink for the live robot.

A reader thread owns the port: it reads, feeds the LinkHost, sends heartbeats and, when the
port fails (pyserial raises SerialException, or a bare OSError from the ioctl behind
``in_waiting``), closes it and retries until it opens again, then starts a new session
disarmed. Ports are opened exclusively; stable ``/dev/serial/by-id/...`` paths (symlinks)
are what to pass, since ``/dev/ttyACM0`` may name another device after a replug.
"""

from __future__ import annotations

import errno
import os
import stat
import threading
import time
from collections.abc import Callable

import serial

from wmrtrack.drivers.link_host import HostConfig, HostLinkMixin, LinkHost
from wmrtrack.drivers.protocol import PROTOCOL_VERSION, HelloAck


class LinkUnavailable(ConnectionError):
    """The serial port could not be opened, or the board did not answer."""


class NotASerialPort(LinkUnavailable):
    """The path opened, but is no serial port (/dev/null, a pipe): the user's mistake, not
    a board that is away."""


def _not_a_serial_port(port: str) -> str:
    """Why ``port`` cannot be a serial port, from what the file system says of it ("" when
    it may be one, or does not exist: a board not plugged in is another matter)."""
    try:
        mode = os.stat(port).st_mode
    except FileNotFoundError:
        return ""
    except OSError as exc:
        return f"{port}: {exc.strerror}"
    if stat.S_ISDIR(mode):
        return f"{port} is a folder, not a serial port"
    if not stat.S_ISCHR(mode):
        return f"{port} is not a serial port (not a character device)"
    return ""


class ProtocolMismatch(LinkUnavailable):
    """The board answers, but in another protocol version than this host speaks."""


class SerialLink(HostLinkMixin):
    """MotorLink on a serial port. Use as a context manager, or open() / close()."""

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 921_600,
        clock: Callable[[], float] = time.monotonic,
        config: HostConfig | None = None,
        reconnect_period_s: float = 0.1,
        read_timeout_s: float = 0.005,
        serial_factory: Callable[[], serial.Serial] = serial.Serial,
    ) -> None:
        self.port = port
        self.baudrate = baudrate
        self.clock = clock
        self.reconnect_period_s = reconnect_period_s
        self.read_timeout_s = read_timeout_s
        self._factory = serial_factory
        self.host = LinkHost(self._write, clock, config)
        self._ser: serial.Serial | None = None
        self._broken = False
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ life cycle

    def open(self) -> SerialLink:
        """Open the port (raising LinkUnavailable if it cannot be, NotASerialPort if it is
        no serial port at all) and start the reader."""
        reason = _not_a_serial_port(self.port)
        if reason:
            raise NotASerialPort(reason)
        try:
            self._open_port()
        except (serial.SerialException, OSError) as exc:
            # pyserial reports a device that takes no terminal settings (ENOTTY) only in
            # its message; the errno is gone by then
            if getattr(exc, "errno", None) == errno.ENOTTY or "Inappropriate ioctl" in str(exc):
                raise NotASerialPort(f"{self.port} is not a serial port (not a terminal)") from None
            raise LinkUnavailable(f"cannot open {self.port}: {exc}") from None
        self._thread = threading.Thread(target=self._reader, name="serial-link", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop torque, disarm, and release the port."""
        self.host.stop()
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._close_port("closed")

    def __enter__(self) -> SerialLink:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def resolved_port(self) -> str:
        """The device node behind ``port`` (by-id symlinks resolved)."""
        return os.path.realpath(self.port)

    # ---------------------------------------- MotorLink (the rest from HostLinkMixin)

    def hello(self, timeout_s: float = 1.0) -> HelloAck:
        """Say HELLO and wait for the versions.

        Raises
        ------
        ProtocolMismatch
            The board's HELLO_ACK (or the header of the frames it sends) names another
            protocol version: its fields may not mean what this host reads in them.
        LinkUnavailable
            No HELLO_ACK within ``timeout_s``.
        """
        self.host.versions = None
        self.host.hello()
        if not self.wait_for(lambda: self.host.versions is not None, timeout_s):
            other = self.host.decoder.stats.last_bad_version
            if other is not None:
                raise ProtocolMismatch(
                    f"the board at {self.port} sends frames of protocol version {other}, "
                    f"this host speaks version {PROTOCOL_VERSION}; not using it"
                )
            raise LinkUnavailable(f"no HELLO_ACK from {self.port} within {timeout_s:.1f} s")
        versions = self.host.versions
        assert versions is not None
        if versions.protocol_version != PROTOCOL_VERSION:
            raise ProtocolMismatch(
                f"the board at {self.port} speaks protocol version "
                f"{versions.protocol_version}, this host speaks version {PROTOCOL_VERSION}; "
                "not using it"
            )
        return versions

    def wait_for(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Poll ``condition`` until it holds or ``timeout_s`` passes on the link's clock."""
        deadline = self.clock() + timeout_s
        while not condition():
            if self.clock() >= deadline:
                return False
            self._closing.wait(0.001)
        return True

    # ------------------------------------------------------------------ the reader thread

    def _reader(self) -> None:
        while not self._closing.is_set():
            ser = self._ser
            if ser is None or self._broken:
                self._close_port(self.host.disconnect_reason or "write failed")
                if self._closing.wait(self.reconnect_period_s):
                    break
                try:
                    self._open_port()
                except (serial.SerialException, OSError):
                    continue
                continue
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError) as exc:
                self._close_port(f"read failed: {exc}")
                continue
            if data:
                self.host.feed(data)
            self.host.tick()

    def _open_port(self) -> None:
        ser = self._factory()
        ser.port = self.port
        ser.baudrate = self.baudrate
        ser.timeout = self.read_timeout_s
        ser.write_timeout = 0.05
        ser.exclusive = True  # a second program driving the motors is never what anyone wants
        ser.open()
        self._ser = ser
        self._broken = False
        self.host.connect()

    def _close_port(self, reason: str) -> None:
        ser, self._ser = self._ser, None
        self.host.disconnect(reason)
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass  # the device is already gone; nothing left to release

    def _write(self, data: bytes) -> None:
        ser = self._ser
        if ser is None:
            raise OSError("serial port is not open")
        try:
            ser.write(data)
        except (serial.SerialException, OSError):
            self._broken = True  # the reader thread closes and reopens
            raise
