"""The emulated board and simulated robot served on a file descriptor, on wall time.

``BoardServer`` runs EmulatedBoard + RobotPlant in a thread behind a pseudo-terminal (so
anything that opens a serial port can talk to it: `wmrtrack emulate --pty`, the pty tests,
the benchmark) or behind a pair of plain descriptors such as stdin/stdout. In pty mode it
can be "unplugged" and "replugged" like a USB adapter: the pty closes (the host's reads fail
with EIO) and a new one appears behind the same symlink, as /dev/serial/by-id/ links do.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections.abc import Callable

from wmrtrack.drivers.sim.emulated_board import BoardConfig, EmulatedBoard
from wmrtrack.drivers.sim.plant import RobotPlant

_MAX_WAIT_S = 0.002  # [s] the plant is integrated at least this often, even on a quiet line
_PTY_PREFIXES = ("/dev/pts/", "/dev/ttys")  # where ptys live (Linux, macOS)


class LinkPathError(ValueError):
    """``link_path`` names something other than a symlink to a pty; it is never deleted."""


def _is_pty_link(path: str) -> bool:
    """A symlink to a pseudo-terminal: one an emulator made (this one, or an earlier one
    that left it behind). Nothing else at ``link_path`` is ours to delete."""
    return os.path.islink(path) and os.readlink(path).startswith(_PTY_PREFIXES)


def check_link_path(path: str) -> None:
    """Refuse a ``link_path`` the server could not create or would have to delete a file
    for: only a missing name or a stale symlink to a pty may be (re)placed there."""
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise LinkPathError(f"{path}: no folder {parent}")
    try:
        os.lstat(path)
    except FileNotFoundError:
        pass
    except OSError as exc:
        # a name too long for the file system: lexists() says False and the symlink call
        # failed later, reported as "cannot create the pseudo-terminal" (exit 4)
        shown = path if len(path) <= 60 else path[:59] + "…"
        raise LinkPathError(f"{shown}: {exc.strerror}") from None
    if os.path.lexists(path) and not _is_pty_link(path):
        what = "a folder" if os.path.isdir(path) else "a file, not a symlink to a pty"
        raise LinkPathError(f"{path} exists and is {what}; it is not replaced")


class BoardServer:
    """Serve one emulated board; start() it, then open ``path`` with any serial client."""

    def __init__(
        self,
        plant: RobotPlant,
        config: BoardConfig | None = None,
        *,
        link_path: str | None = None,
        fds: tuple[int, int] | None = None,
        clock: Callable[[], float] = time.monotonic,
        seed: int = 0,
        telemetry_noise_radps: float = 0.0,
        on_advance: Callable[[float, RobotPlant], None] | None = None,
    ) -> None:
        """``fds`` = (read_fd, write_fd) serves on those instead of a new pty; ``link_path``
        (pty mode) is a symlink kept pointing at the current pty; ``on_advance(t, plant)`` is
        called after each plant step (the simulation publishes the true pose with it)."""
        self.plant = plant
        self.on_advance = on_advance
        self.clock = clock
        self.link_path = link_path
        self.board = EmulatedBoard(
            plant, config, t_s=clock(), seed=seed, telemetry_noise_radps=telemetry_noise_radps
        )
        self.tx_dropped = 0  # bytes the board could not send because nobody was reading
        # fault injection: drop everything the board sends (a broken TX wire, a hung UART)
        self.tx_muted = False
        self.device_path: str | None = None
        self._fixed_fds = fds
        self._rfd: int | None = None
        self._wfd: int | None = None
        self._slave_fd: int | None = None
        self._wake_r, self._wake_w = os.pipe()
        self._requests: list[str] = []
        self._done = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        # set when served on plain descriptors and the input ends (EOF): the host is gone
        # for good, so the thread stops; `wmrtrack emulate --stdio` then ends at once
        self.input_closed = threading.Event()

    @property
    def path(self) -> str:
        """What a host should open: the symlink if there is one, else the pty device."""
        if self.link_path is not None:
            return self.link_path
        if self.device_path is None:
            raise RuntimeError("BoardServer not started, or serving plain descriptors")
        return self.device_path

    def start(self) -> BoardServer:
        """Serve; raises LinkPathError (before anything is opened) for a bad ``link_path``."""
        if self._fixed_fds is None and self.link_path is not None:
            check_link_path(self.link_path)
        if self._fixed_fds is not None:
            self._rfd, self._wfd = self._fixed_fds
        else:
            self._open_pty()
        self._last_s = self.clock()
        self._thread = threading.Thread(target=self._run, name="emulated-board", daemon=True)
        self._thread.start()
        return self

    def unplug(self) -> None:
        """Close the pty as a pulled USB cable would; the host sees its port fail."""
        self._request("unplug")

    def replug(self) -> None:
        """A new pty behind the same symlink; the board keeps its state (and faults)."""
        self._request("replug")

    def stop(self) -> None:
        self._stop = True
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._fixed_fds is None:
            self._close_pty()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> BoardServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ the thread

    def _run(self) -> None:
        board = self.board
        while not self._stop:
            self._serve_requests()
            rfd = self._rfd
            now = self.clock()
            wait_s = min(_MAX_WAIT_S, max(0.0, board.next_deadline_s() - now))
            watch = [self._wake_r] + ([rfd] if rfd is not None else [])
            ready, _, _ = select.select(watch, [], [], wait_s)
            if self._wake_r in ready:
                os.read(self._wake_r, 64)
            now = self.clock()
            if now > self._last_s:
                self.plant.advance(now - self._last_s)  # up to now with the old torque
                self._last_s = now
                if self.on_advance is not None:
                    self.on_advance(now, self.plant)
            if rfd is not None and rfd in ready:
                try:
                    data = os.read(rfd, 4096)
                except OSError:
                    data = b""
                if not data and self._fixed_fds is not None:
                    # readable with nothing to read is end of input; select would report it
                    # again at once, forever. (A pty reads b"" only while unplugged.)
                    self.input_closed.set()
                    return
                if data:
                    self._transmit(board.receive(data, now))
            self._transmit(board.update(now))

    def _transmit(self, data: bytes) -> None:
        if not data:
            return
        if self._wfd is None or self.tx_muted:
            self.tx_dropped += len(data)
            return
        try:
            sent = os.write(self._wfd, data)
        except OSError:  # nobody draining the line: a UART would drop them too
            sent = 0
        self.tx_dropped += len(data) - sent

    def _request(self, what: str) -> None:
        with self._done:
            self._requests.append(what)
            os.write(self._wake_w, b"x")
            self._done.wait_for(lambda: what not in self._requests, timeout=2.0)

    def _serve_requests(self) -> None:
        with self._done:
            while self._requests:
                what = self._requests.pop(0)
                if what == "unplug":
                    self._close_pty()
                elif what == "replug" and self._rfd is None:
                    self._open_pty()
                self._done.notify_all()

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: the line carries binary frames
        os.set_blocking(master, False)
        self._rfd = self._wfd = master
        # holding the slave open keeps the master readable while no host is attached
        self._slave_fd = slave
        self.device_path = os.ttyname(slave)
        if self.link_path is not None:
            if _is_pty_link(self.link_path):  # stale, from an earlier emulator
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.link_path)
            # fails rather than replaces if anything else has appeared there meanwhile
            os.symlink(self.device_path, self.link_path)

    def _close_pty(self) -> None:
        if self.link_path is not None and self._is_our_link():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)
        for fd in {self._rfd, self._slave_fd} - {None}:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._rfd = self._wfd = self._slave_fd = None

    def _is_our_link(self) -> bool:
        """The symlink still points at our pty (a user may have replaced it meanwhile)."""
        try:
            return self.device_path is not None and (
                os.readlink(self.link_path) == self.device_path
            )
        except OSError:
            return False
