"""Live camera: cv2.VideoCapture with a grabber thread that keeps only the newest frame.

Why a thread: OpenCV's capture queues frames inside the driver (V4L2 keeps several buffers),
so a loop that calls ``cap.read()`` once per tick gets a frame that may be several periods
old. The grabber dequeues every frame as soon as the driver has it, stamps it with the
injected clock right after ``grab()`` (before the decode in ``retrieve()``), and keeps only
the newest; ``read()`` hands out that one, at most once. Frames overwritten before anyone
read them are counted as dropped.

Failure handling: the grabber may block inside the driver when a camera stalls, so stall
detection runs on the reader's side — no frame for ``stall_timeout_s`` (first frame:
``first_frame_timeout_s``) latches ``failure``. A capture that reports no frame several
times in a row (unplugged, end of a file) or raises latches ``failure`` too. After a failure
``read()`` returns None at once; the app decides what to do (DESIGN.md: drivers report, the
app decides).

A video file can stand in for the camera (``run --camera clip.avi``): it is opened with the
same class and played as a camera would deliver it — one frame per period of its own frame
rate on the injected clock, at its own size — so the loop meets the same timing and the
same failure (the end of the file is a camera that stops delivering).

Settings cameras ignore are common (asking 1920×1080 from a 720p camera, or a frame rate the
chosen pixel format cannot sustain); they are read back after setting and listed in
``warnings`` rather than raised.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from wmrtrack.drivers.interfaces import Frame

# V4L2 exposure_time_absolute is in units of 100 µs
_V4L2_EXPOSURE_UNIT_S = 100e-6
# V4L2_EXPOSURE_MANUAL / V4L2_EXPOSURE_APERTURE_PRIORITY, passed through by OpenCV's backend
_V4L2_AUTO_EXPOSURE_MANUAL = 1.0
_V4L2_AUTO_EXPOSURE_AUTO = 3.0
# a corrupt MJPG frame makes one grab fail; a lost device makes every grab fail
_MAX_CONSECUTIVE_GRAB_FAILURES = 3
# stall allowance when neither the settings nor the device tell the frame rate [s]
_UNKNOWN_RATE_STALL_S = 0.5
# a buffer timestamp older than this at grab time is not on our clock [s]
_MAX_BUFFER_AGE_S = 1.0
# how often a waiting read() re-checks for a stall [s]
_POLL_S = 0.01


class CameraError(OSError):
    """The camera (or video file) could not be opened or read."""


class Capture(Protocol):
    """The part of cv2.VideoCapture the driver uses (so tests can inject a fake)."""

    def isOpened(self) -> bool: ...  # OpenCV's camelCase

    def set(self, prop: int, value: float) -> bool: ...

    def get(self, prop: int) -> float: ...

    def grab(self) -> bool: ...

    def retrieve(self) -> tuple[bool, np.ndarray | None]: ...

    def release(self) -> None: ...


CaptureFactory = Callable[[int | str, int], Capture]


@dataclass(frozen=True)
class CameraSettings:
    """What to open and how.

    Parameters
    ----------
    device
        Camera index (``0``, or the string ``"0"``), a ``/dev/video*`` node (both opened with
        V4L2 on Linux), or any other string (a file, URL or pipeline) passed to
        cv2.VideoCapture as is.
    width, height
        Requested image size [px]; None keeps the device's default.
    fps
        Requested frame rate [1/s]; None keeps the device's default.
    exposure_s
        Manual exposure time [s] (converted to the V4L2 unit of 100 µs); None: auto exposure.
    buffer_size
        Driver-side queue length in frames (CAP_PROP_BUFFERSIZE); 1 keeps latency lowest.
    fourcc
        Pixel format, e.g. ``"MJPG"`` (most USB cameras give 720p at 30 fps only in MJPG);
        None keeps the device's default.
    """

    device: int | str
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    exposure_s: float | None = None
    buffer_size: int = 1
    fourcc: str | None = None

    def __post_init__(self) -> None:
        positive = {"width": self.width, "height": self.height, "fps": self.fps}
        positive["exposure_s"] = self.exposure_s
        for name, value in positive.items():
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"camera {name} must be positive, got {value}")
        if self.buffer_size < 1:
            raise ValueError(f"camera buffer_size must be at least 1, got {self.buffer_size}")
        if self.fourcc is not None and len(self.fourcc) != 4:
            raise ValueError(f"camera fourcc must be 4 characters, got {self.fourcc!r}")


def resolve_device(device: int | str) -> tuple[int | str, int]:
    """The VideoCapture source and backend (API preference) for ``device``."""
    if isinstance(device, str) and device.isdigit():
        device = int(device)
    is_v4l2 = isinstance(device, int) or device.startswith("/dev/video")
    if is_v4l2 and sys.platform.startswith("linux"):
        return device, cv2.CAP_V4L2
    return device, cv2.CAP_ANY


def is_video_file(device: int | str) -> bool:
    """Whether ``device`` names a video file (an existing regular file), not a camera."""
    if isinstance(device, int) or device.isdigit() or device.startswith("/dev/"):
        return False
    return Path(device).is_file()


def _open_cv2_capture(source: int | str, api: int) -> Capture:
    # OpenCV prints its own multi-line warnings when a device is missing; CameraError says it
    # once, in one line
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        return cv2.VideoCapture(source, api)
    finally:
        cv2.utils.logging.setLogLevel(level)


class LiveCamera:
    """A FrameSource over a live camera (or anything cv2.VideoCapture opens).

    Opens the device in the constructor (raising CameraError), then grabs on a background
    thread until ``close()``. Use as a context manager or call ``close()``.

    Parameters
    ----------
    settings
        Device and capture settings.
    clock
        Timestamp source for ``Frame.t_s`` and for stall detection [s].
    stall_timeout_s
        No new frame for this long → ``failure``. None: three frame periods of
        ``settings.fps``, else of the rate the device reports, else 0.5 s. Note that UVC
        cameras on auto exposure may lower their frame rate in dim light; give a manual
        ``exposure_s`` or a longer timeout if that trips the stall.
    first_frame_timeout_s
        Allowance for the first frame (cameras take a while to start streaming).
    capture_factory
        ``(source, api) -> capture``; cv2.VideoCapture by default, a fake in tests.
    latency_s
        Exposure → grab latency [s] assumed when the capture gives no buffer timestamp: a
        frame's ``t_s`` is then its grab time minus this.
    paced
        Deliver no faster than the capture's frame rate (``settings.fps``, else the rate it
        reports) on ``clock``: what a video file standing in for a camera needs, since it
        decodes as fast as it is asked. Default: paced when the device is a video file.
    """

    def __init__(
        self,
        settings: CameraSettings,
        *,
        clock: Callable[[], float] = time.monotonic,
        stall_timeout_s: float | None = None,
        first_frame_timeout_s: float = 3.0,
        capture_factory: CaptureFactory = _open_cv2_capture,
        paced: bool | None = None,
        latency_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(latency_s) and 0.0 <= latency_s < _MAX_BUFFER_AGE_S):
            raise ValueError(f"camera latency must be in [0, {_MAX_BUFFER_AGE_S:g}) s")
        self.latency_s = latency_s
        # how t_s was obtained: the driver's buffer timestamp, or the grab time − latency_s
        self.timestamp_source = "grab time - latency_s"
        self.buffer_timestamps = 0
        self.settings = settings
        self.clock = clock
        self.first_frame_timeout_s = first_frame_timeout_s
        self.warnings: list[str] = []
        self.frames_grabbed = 0
        self.frames_dropped = 0
        self.frames_returned = 0

        self._name = f"camera {settings.device!r}"
        source, self._api = resolve_device(settings.device)
        try:
            cap = capture_factory(source, self._api)
            opened = cap.isOpened()
        except (cv2.error, OSError) as exc:
            raise CameraError(f"cannot open {self._name}: {exc}") from None
        if not opened:
            cap.release()
            raise CameraError(f"cannot open {self._name}: no such device, busy, or unreadable")
        self._cap = cap
        self._apply_settings()
        fps = settings.fps or cap.get(cv2.CAP_PROP_FPS)
        fps = fps if math.isfinite(fps) and fps > 0 else 0.0
        if stall_timeout_s is None:
            stall_timeout_s = 3.0 / fps if fps > 0 else _UNKNOWN_RATE_STALL_S
        self.stall_timeout_s = stall_timeout_s
        if paced is None:
            paced = is_video_file(settings.device)
        if paced and fps <= 0:
            cap.release()
            raise CameraError(f"cannot pace {self._name}: it reports no frame rate")
        self._pace_period_s = 1.0 / fps if paced else None
        self.paced = paced
        self.fps = fps  # nominal frame rate [1/s]; 0 when neither settings nor device tell

        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._latest_read = True  # nothing unread yet
        self._failure: str | None = None
        self._started_t_s = clock()
        self._last_frame_t_s: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._grab_loop, name="camera-grabber", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ settings

    def _apply_settings(self) -> None:
        s, cap = self.settings, self._cap
        # V4L2 takes the pixel format before the size, and the size before the rate
        if s.fourcc is not None:
            code = cv2.VideoWriter.fourcc(*s.fourcc)
            cap.set(cv2.CAP_PROP_FOURCC, code)
            got = int(cap.get(cv2.CAP_PROP_FOURCC))
            if got != code:
                self.warnings.append(f"{self._name}: asked pixel format {s.fourcc}, got {got:#x}")
        if s.width is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, s.width)
        if s.height is not None:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, s.height)
        if s.width is not None or s.height is not None:
            w = round(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            h = round(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            if (s.width or w, s.height or h) != (w, h):
                self.warnings.append(f"{self._name}: asked {s.width}×{s.height} px, got {w}×{h} px")
        if s.fps is not None:
            cap.set(cv2.CAP_PROP_FPS, s.fps)
            got_fps = cap.get(cv2.CAP_PROP_FPS)
            if not math.isclose(got_fps, s.fps, rel_tol=0.01):
                self.warnings.append(f"{self._name}: asked {s.fps:g} fps, got {got_fps:g} fps")
        if is_video_file(s.device):
            return  # a file has no driver queue and no exposure
        if not cap.set(cv2.CAP_PROP_BUFFERSIZE, s.buffer_size):
            # harmless: the grabber thread drains the queue anyway, at a little extra latency
            self.warnings.append(f"{self._name}: buffer size {s.buffer_size} not supported")
        self._apply_exposure()

    def _apply_exposure(self) -> None:
        s, cap = self.settings, self._cap
        if s.exposure_s is None:
            if self._api == cv2.CAP_V4L2:
                cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, _V4L2_AUTO_EXPOSURE_AUTO)
            return
        if self._api != cv2.CAP_V4L2:
            self.warnings.append(f"{self._name}: manual exposure is only supported through V4L2")
            return
        value = s.exposure_s / _V4L2_EXPOSURE_UNIT_S
        ok = cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, _V4L2_AUTO_EXPOSURE_MANUAL)
        ok = cap.set(cv2.CAP_PROP_EXPOSURE, value) and ok
        if not ok or not math.isclose(cap.get(cv2.CAP_PROP_EXPOSURE), value, rel_tol=0.05):
            got_s = cap.get(cv2.CAP_PROP_EXPOSURE) * _V4L2_EXPOSURE_UNIT_S
            self.warnings.append(
                f"{self._name}: asked exposure {s.exposure_s * 1e3:g} ms, got {got_s * 1e3:g} ms"
            )

    # ------------------------------------------------------------------ grabber thread

    def _grab_loop(self) -> None:
        failures = 0
        next_due = self.clock()
        try:
            while not self._stop.is_set():
                if self._pace_period_s is not None:
                    # a file plays at its own rate; a late grab does not make the next early
                    wait = next_due - self.clock()
                    if wait > 0 and self._stop.wait(wait):
                        break
                    next_due = max(next_due + self._pace_period_s, self.clock())
                try:
                    grabbed = self._cap.grab()
                    t_grab = self.clock()  # before the decode, not after
                    t_s = self._capture_time(t_grab) if grabbed else t_grab
                    ok, image = self._cap.retrieve() if grabbed else (False, None)
                except (cv2.error, OSError) as exc:
                    self._fail(f"{self._name} failed: {exc}")
                    return
                if not ok or image is None:
                    failures += 1
                    if failures >= _MAX_CONSECUTIVE_GRAB_FAILURES:
                        self._fail(f"{self._name} delivers no frames (unplugged or end of stream)")
                        return
                    continue
                failures = 0
                with self._cond:
                    if not self._latest_read:
                        self.frames_dropped += 1
                    self._latest = Frame(
                        image=image, t_s=t_s, index=self.frames_grabbed, t_grab_s=t_grab
                    )
                    self._latest_read = False
                    self.frames_grabbed += 1
                    self._last_frame_t_s = t_grab
                    self._cond.notify_all()
        finally:
            # the thread owns the capture: releasing it while grab() runs elsewhere can crash
            self._cap.release()

    def _capture_time(self, t_grab: float) -> float:
        """When the frame was exposed, on ``clock``.

        V4L2 stamps each buffer when the driver received it (for UVC cameras: the frame's
        first USB packet, right after the exposure) on CLOCK_MONOTONIC — the clock of
        ``time.monotonic`` — and OpenCV's V4L2 backend hands it out as CAP_PROP_POS_MSEC.
        It is used when it is plausible on our clock (in the last second before the grab);
        anything else (other backends, a file's position, another clock) falls back to the
        grab time minus the configured latency.
        """
        if self._api == cv2.CAP_V4L2 and self.clock is time.monotonic:
            buffer_t = self._cap.get(cv2.CAP_PROP_POS_MSEC) * 1e-3
            if math.isfinite(buffer_t) and 0.0 <= t_grab - buffer_t < _MAX_BUFFER_AGE_S:
                self.buffer_timestamps += 1
                self.timestamp_source = "V4L2 buffer timestamp (CLOCK_MONOTONIC)"
                return buffer_t
        return t_grab - self.latency_s

    def _fail(self, reason: str) -> None:
        with self._cond:
            if self._failure is None:
                self._failure = reason
            self._cond.notify_all()

    # ------------------------------------------------------------------ FrameSource

    def _check_stall_locked(self) -> None:
        if self._failure is not None or self._stop.is_set():
            return
        now = self.clock()
        if self._last_frame_t_s is None:
            if now - self._started_t_s > self.first_frame_timeout_s:
                self._failure = (
                    f"{self._name} stalled: no first frame within {self.first_frame_timeout_s:g} s"
                )
        elif now - self._last_frame_t_s > self.stall_timeout_s:
            self._failure = f"{self._name} stalled: no frame for {now - self._last_frame_t_s:.3f} s"

    @property
    def failure(self) -> str | None:
        """Why the camera stopped delivering (one line), or None while it is healthy."""
        with self._cond:
            self._check_stall_locked()
            return self._failure

    def read(self, timeout_s: float | None = None) -> Frame | None:
        """The newest frame not yet returned, waiting at most ``timeout_s`` for one.

        Returns None on timeout, after a failure (see ``failure``), or after ``close()``.
        The default timeout is ``stall_timeout_s`` (the first frame: its own allowance).
        """
        with self._cond:
            if timeout_s is None:
                first = self._last_frame_t_s is None
                timeout_s = self.first_frame_timeout_s if first else self.stall_timeout_s
            deadline = time.monotonic() + timeout_s
            while True:
                self._check_stall_locked()
                if self._failure is not None or self._stop.is_set():
                    return None
                if not self._latest_read and self._latest is not None:
                    self._latest_read = True
                    self.frames_returned += 1
                    return self._latest
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(min(remaining, _POLL_S))

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop grabbing; the capture is released when the grabber's last grab returns."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)

    def __enter__(self) -> LiveCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
