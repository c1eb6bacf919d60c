"""The simulated robot's true pose, published from the emulator process to a synthetic
camera in another process (`wmrtrack emulate --pose-socket` → `wmrtrack run --camera
synthetic`). A UNIX datagram socket: no connection to keep, a lost datagram costs nothing,
and the reader always takes the newest.

This is simulation plumbing only: a real robot has no such channel, its pose comes from the
camera.
"""

from __future__ import annotations

import bisect
import contextlib
import os
import socket
import stat
import struct
import threading
from collections import deque

from wmrtrack.control.types import Pose, Twist

_FORMAT = struct.Struct("<6d")  # t_s, x_m, y_m, heading_rad, v_mps, omega_radps
_HISTORY_SAMPLES = 4000  # the emulator publishes every plant step (~1 ms): 4 s of past


class PoseChannelError(ValueError):
    """The socket path names something that is not a socket; it is never deleted."""


# sun_path of struct sockaddr_un is 108 bytes on Linux, the last one the terminating NUL
_MAX_SOCKET_PATH_BYTES = 107


def check_socket_path(path: str) -> None:
    """Refuse a path holding anything but a (stale) socket, or in a missing folder: the
    subscriber deletes and re-binds a socket there, and nothing else may be deleted. Also
    a path too long for a UNIX socket address: the publisher's sendto() fails on it every
    time, silently by design (nobody listening), so the emulator would run and the synthetic
    camera never see the robot."""
    size = len(os.fsencode(path))
    if size > _MAX_SOCKET_PATH_BYTES:
        raise PoseChannelError(
            f"{path[:40]}…: {size} bytes, a UNIX socket path has at most "
            f"{_MAX_SOCKET_PATH_BYTES} (pick a shorter one, e.g. in /tmp)"
        )
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise PoseChannelError(f"{path}: no folder {parent}")
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise PoseChannelError(f"{path} exists and is not a socket; it is not replaced")


class PosePublisher:
    """Sends (t, pose, twist) datagrams to ``path`` when someone listens there."""

    def __init__(self, path: str) -> None:
        check_socket_path(path)  # a file there would swallow every pose, silently
        self.path = path
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0

    def publish(self, t_s: float, pose: Pose, twist: Twist) -> None:
        data = _FORMAT.pack(
            t_s, pose.x_m, pose.y_m, pose.heading_rad, twist.v_mps, twist.omega_radps
        )
        try:
            self._sock.sendto(data, self.path)
            self.sent += 1
        except (FileNotFoundError, ConnectionRefusedError, BlockingIOError, OSError):
            pass  # nobody listening (yet), or the listener is behind: drop

    def close(self) -> None:
        self._sock.close()


class PoseSubscriber:
    """Binds ``path`` and hands out the newest pose received."""

    def __init__(self, path: str) -> None:
        """Raises PoseChannelError when ``path`` holds anything but a stale socket."""
        check_socket_path(path)
        self.path = path
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)  # a socket left by an earlier subscriber
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(path)
        self._inode = os.lstat(path).st_ino
        self._sock.setblocking(False)
        self._latest: tuple[float, Pose, Twist] | None = None
        # what a camera with latency needs: where the robot was a while ago
        self._history: deque[tuple[float, Pose, Twist]] = deque(maxlen=_HISTORY_SAMPLES)
        self._lock = threading.Lock()

    def latest(self) -> tuple[float, Pose, Twist] | None:
        # the camera (at) and the loop's scoring (latest) read from different threads
        with self._lock:
            while True:
                try:
                    data = self._sock.recv(_FORMAT.size)
                except BlockingIOError:
                    return self._latest
                if len(data) == _FORMAT.size:
                    t, x, y, h, v, w = _FORMAT.unpack(data)
                    self._latest = (t, Pose(x, y, h), Twist(v, w))
                    self._history.append(self._latest)

    def at(self, t_s: float) -> tuple[float, Pose, Twist] | None:
        """The newest state published at or before ``t_s`` (the oldest kept if all are
        newer; None before the first)."""
        self.latest()
        with self._lock:
            history = list(self._history)
        if not history:
            return None
        i = bisect.bisect_right([h[0] for h in history], t_s) - 1
        return history[max(i, 0)]

    def close(self) -> None:
        self._sock.close()
        # only the socket we bound: something else may have taken the name since
        with contextlib.suppress(OSError):
            if os.lstat(self.path).st_ino == self._inode:
                os.unlink(self.path)
