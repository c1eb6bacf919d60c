"""The C firmware's ``hw=sim`` build (firmware/build/sim.elf) running in QEMU.

``QemuBoard`` starts ``qemu-system-arm -M netduinoplus2`` (an STM32F405) with the firmware,
its USART1 (the link) and USART2 (the simulated robot's pose) on two pseudo-terminals. It
starts the machine paused (``-S``), asks QMP for the two pty paths, opens the pose pty and
writes the start pose to it, and only then lets the firmware run: nothing the board says is
lost to a pty nobody holds yet. A reader thread drains the pose pty for as long as QEMU
runs, because QEMU stops (holding its lock, deaf to SIGTERM) once some 20-30 KB of output
wait unread. ``stop()`` ends QEMU with QMP ``quit``, then SIGTERM, then SIGKILL.

The link pty is the host's to open, like any serial port: ``link_path``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

from wmrtrack.control.types import Pose
from wmrtrack.drivers.protocol import FrameDecoder, encode_frame

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
SIM_ELF = FIRMWARE_DIR / "build" / "sim.elf"
QEMU = "qemu-system-arm"
SIM_POSE = 0xF0  # board → host: u32 t_us, f32 x, y, φ, v, ω (firmware/src/hw_sim.c)
SIM_SET_POSE = 0xF1  # host → board: f32 x, y, φ
_POSE = struct.Struct("<Ifffff")
_START_TIMEOUT_S = 10.0
_PTY_TIMER_S = 1.05  # [s] QEMU's pty "is anyone there" timer (1 s), and a little margin


class QemuError(RuntimeError):
    """QEMU is missing, would not start, or did not answer QMP."""


def qemu_available() -> str:
    """Why the firmware cannot be emulated here, or "" when it can."""
    if shutil.which(QEMU) is None:
        return f"{QEMU} not installed"
    return ""


PoseCallback = Callable[[float, float, float, float, float, float], None]


class QemuBoard:
    """Run one firmware image; ``start()``, open ``link_path``, ``stop()``."""

    def __init__(
        self,
        elf: str | os.PathLike = SIM_ELF,
        *,
        start_pose: Pose | None = None,
        icount_shift: int | None = None,
        on_pose: PoseCallback | None = None,
    ) -> None:
        """``icount_shift`` = N runs the guest on instruction counting (-icount shift=N): a
        deterministic guest timeline, 2^N ns an instruction. ``on_pose(t_host_s, x, y, φ,
        v, ω)`` is called from the reader thread for every pose the firmware sends, dated
        on the host's monotonic clock (``t_host_s``)."""
        self.elf = Path(elf)
        self.start_pose = start_pose
        self.icount_shift = icount_shift
        self.on_pose = on_pose
        self.link_path = ""
        self.pose_path = ""
        self.poses_received = 0
        self.latest_pose: tuple[float, float, float, float, float, float] | None = None
        self.stop_how = ""  # "quit", "SIGTERM" or "SIGKILL": how stop() ended QEMU
        self._proc: subprocess.Popen | None = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._qmp: socket.socket | None = None
        self._qmp_buf = b""
        self._pose_fd: int | None = None
        self._link_hold_fd: int | None = None
        self._reader: threading.Thread | None = None
        self._stopping = threading.Event()
        self._started_s = 0.0

    # ------------------------------------------------------------------ life cycle

    def start(self) -> QemuBoard:
        why = qemu_available()
        if why:
            raise QemuError(why)
        if not self.elf.is_file():
            raise QemuError(f"no firmware image {self.elf} (make -C firmware builds it)")
        try:
            with open(self.elf, "rb") as fh:
                magic = fh.read(4)
        except OSError as exc:
            raise QemuError(f"{self.elf}: cannot read: {exc.strerror}") from None
        if magic != b"\x7fELF":
            # QEMU would load it, fail, and drop its QMP socket mid-handshake
            raise QemuError(f"{self.elf} is not an ELF image (make -C firmware builds one)")
        self._tmp = tempfile.TemporaryDirectory(prefix="wmr-qemu-")
        qmp_path = os.path.join(self._tmp.name, "qmp.sock")
        cmd = [
            QEMU,
            *("-M", "netduinoplus2", "-nodefaults", "-display", "none", "-monitor", "none"),
            *("-kernel", str(self.elf), "-serial", "pty", "-serial", "pty", "-S"),
            *("-qmp", f"unix:{qmp_path},server=on,wait=off"),
        ]
        if self.icount_shift is not None:
            cmd += ["-icount", f"shift={self.icount_shift}"]
        self._started_s = time.monotonic()
        try:
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                start_new_session=True,  # Ctrl-C in a terminal reaches us, not QEMU
                preexec_fn=_tight_timers,
            )
            self._qmp_connect(qmp_path)
            ptys = self._ptys()
            self.link_path, self.pose_path = ptys["serial0"], ptys["serial1"]
            self._pose_fd = os.open(self.pose_path, os.O_RDWR | os.O_NOCTTY)
            tty.setraw(self._pose_fd)
            # Held open (never read) for QEMU's life: QEMU looks at a pty it thinks nobody
            # holds only once a second, reading nothing and dropping what it writes
            # meanwhile, and would do so again after every host that closes the port. Held,
            # the line stays "connected"; while no host reads, at most one session timeout
            # of telemetry (1 s, ~9 KB) waits in the pty, far from QEMU's ~20 KB stall.
            self._link_hold_fd = os.open(self.link_path, os.O_RDWR | os.O_NOCTTY)
            tty.setraw(self._link_hold_fd)
            start_frame = b""
            if self.start_pose is not None:
                p = self.start_pose
                payload = struct.pack("<fff", p.x_m, p.y_m, p.heading_rad)
                start_frame = encode_frame(SIM_SET_POSE, 0, payload)
            os.write(self._pose_fd, b"\x00" + start_frame)
            self._reader = threading.Thread(target=self._drain, name="qemu-pose", daemon=True)
            self._reader.start()
            self._qmp_command("cont")
            self._wait_connected()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """End QEMU: QMP quit, then SIGTERM, SIGKILL last; the pose reader drains meanwhile."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            self.stop_how = "quit"
            with contextlib.suppress(OSError, QemuError):
                self._qmp_command("quit", timeout_s=1.0)
            for how, sig in (("SIGTERM", signal.SIGTERM), ("SIGKILL", signal.SIGKILL)):
                try:
                    proc.wait(timeout=2.0)
                    break
                except subprocess.TimeoutExpired:
                    self.stop_how = how
                    with contextlib.suppress(ProcessLookupError):
                        proc.send_signal(sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=2.0)
        self._stopping.set()
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        for fd in (self._pose_fd, self._link_hold_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._pose_fd = self._link_hold_fd = None
        if self._qmp is not None:
            self._qmp.close()
            self._qmp = None
        if proc is not None and proc.stderr is not None:
            proc.stderr.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def __enter__(self) -> QemuBoard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ QMP

    def _qmp_connect(self, path: str) -> None:
        deadline = time.monotonic() + _START_TIMEOUT_S
        while True:
            if self._proc is not None and self._proc.poll() is not None:
                err = self._proc.stderr.read().decode(errors="replace").strip()
                raise QemuError(f"{QEMU} exited at start: {err.splitlines()[-1] if err else '?'}")
            try:
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                s.connect(path)
                break
            except (FileNotFoundError, ConnectionRefusedError):
                s.close()
                if time.monotonic() > deadline:
                    raise QemuError(f"{QEMU} did not open its QMP socket") from None
                time.sleep(0.02)
        s.settimeout(_START_TIMEOUT_S)
        self._qmp = s
        self._qmp_read()  # the greeting
        self._qmp_command("qmp_capabilities")

    def _qmp_read(self) -> dict:
        assert self._qmp is not None
        while b"\n" not in self._qmp_buf:
            try:
                chunk = self._qmp.recv(65536)
            except ConnectionError:
                chunk = b""  # QEMU died mid-handshake (a reset, not a clean close)
            if not chunk:
                raise QemuError(f"QMP connection closed{self._exit_reason()}")
            self._qmp_buf += chunk
        line, self._qmp_buf = self._qmp_buf.split(b"\n", 1)
        return json.loads(line)

    def _exit_reason(self) -> str:
        """': QEMU's last stderr line' once QEMU has exited, else ''."""
        proc = self._proc
        if proc is None or proc.poll() is None or proc.stderr is None:
            return ""
        with contextlib.suppress(OSError, ValueError):
            err = proc.stderr.read().decode(errors="replace").strip()
            if err:
                return f": {err.splitlines()[-1]}"
        return ""

    def _qmp_command(self, name: str, timeout_s: float = _START_TIMEOUT_S) -> object:
        if self._qmp is None:
            raise QemuError("no QMP connection")
        self._qmp.settimeout(timeout_s)
        self._qmp.sendall(json.dumps({"execute": name}).encode() + b"\n")
        while True:
            try:
                msg = self._qmp_read()
            except TimeoutError:
                raise QemuError(f"QMP {name}: no answer") from None
            if "return" in msg:
                return msg["return"]
            if "error" in msg:
                raise QemuError(f"QMP {name}: {msg['error'].get('desc', msg['error'])}")
            # an asynchronous event (e.g. SHUTDOWN after quit): keep reading

    def _ptys(self) -> dict[str, str]:
        out = {}
        for dev in self._qmp_command("query-chardev"):  # type: ignore[union-attr]
            name = dev.get("filename", "")
            if name.startswith("pty:"):
                out[dev["label"]] = name[4:]
        if "serial0" not in out or "serial1" not in out:
            raise QemuError(f"QEMU gave no ptys for serial0/serial1: {out}")
        return out

    def _wait_connected(self) -> None:
        """Until QEMU reads both ptys. QEMU 7.2 starts reading a pty only when a timer,
        armed for 1 s when it creates the pty, finds the other side held (writing works
        earlier: the firmware's output triggers its own check). So: 1 s of QEMU's life and
        then the start pose coming back; a host that opens the link then is answered at once.
        """
        deadline = time.monotonic() + _START_TIMEOUT_S
        p = self.start_pose
        while True:
            pose = self.latest_pose
            aged = time.monotonic() - self._started_s >= _PTY_TIMER_S
            if (
                aged
                and pose is not None
                and (p is None or (abs(pose[1] - p.x_m) < 1e-3 and abs(pose[2] - p.y_m) < 1e-3))
            ):
                return
            if time.monotonic() > deadline or not self.running():
                raise QemuError("QEMU never opened its ptys")
            time.sleep(0.01)

    # ------------------------------------------------------------------ pose reader

    def _drain(self) -> None:
        import select

        fd = self._pose_fd
        assert fd is not None
        decoder = FrameDecoder()
        while not self._stopping.is_set():
            ready, _, _ = select.select([fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(fd, 65536)
            except OSError:  # QEMU has gone: its side of the pty closed
                if not self.running():
                    return
                time.sleep(0.01)
                continue
            poses = [
                _POSE.unpack(f.payload)
                for f in decoder.feed(data)
                if f.msg_type == SIM_POSE and len(f.payload) == _POSE.size
            ]
            if not poses:
                continue
            # poses read together (one a tick; several after a pause of this thread) are
            # dated on the host clock by their board-time distance from the newest: "now"
            now = time.monotonic()
            newest_us = poses[-1][0]
            for t_us, x, y, phi, v, w in poses:
                self.poses_received += 1
                t_host = now - ((newest_us - t_us) & 0xFFFFFFFF) * 1e-6
                self.latest_pose = (t_host, x, y, phi, v, w)
                if self.on_pose is not None:
                    self.on_pose(t_host, x, y, phi, v, w)


def _tight_timers() -> None:
    """In the child, before exec: timer slack 1 ns instead of Linux's 50 µs (inherited by
    QEMU), so its SysTick is restarted a little less late each period (the guest clock's
    lag, see firmware/src/hw.h; a small gain, measured 1-2 % on a busy host)."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK
