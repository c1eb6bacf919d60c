"""The loop on wall time: `wmrtrack run` with a camera (or the synthetic one) and a serial
motor link. Frames are processed on the calling thread (outer law), wheel-speed samples on
an inner thread (torque law); one lock orders them around the shared TrackingLoop.

Every way out — path end, a safety stop, a signal, an exception on either thread — ends in
``TrackingLoop.stop`` (zero torque, disarm) before ``run`` returns or raises.

Ctrl-C, SIGTERM, SIGHUP and SIGQUIT do not raise into whatever the main thread is doing
(a KeyboardInterrupt in the middle of a frame's processing or a serial write can leave a
lock held, and a frame can take a while): their handlers only record the request, and the
inner thread, which looks every ``INNER_POLL_S``, stops the robot at once. The promise:
torque zero and the board disarmed within ``SIGNAL_STOP_BOUND_S`` of the signal; the main
thread then finishes the frame in hand and returns.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType

from wmrtrack.app.config import Config
from wmrtrack.app.loop import TickRecord, TrackingLoop
from wmrtrack.app.perception import FrameResult, Perception
from wmrtrack.control.excitation import Excitation
from wmrtrack.control.path import ReferencePath
from wmrtrack.control.types import Pose
from wmrtrack.drivers.interfaces import Frame, MotorLink

INNER_POLL_S = 0.0005  # [s] how often the inner thread looks for a new wheel-speed sample
# Python hands the GIL to a waiting thread only every switch interval (default 5 ms). With
# frame processing holding it in Python code, the serial reader and the torque thread would
# wait that long per hand-off, a 200 Hz loop's whole period; 0.5 ms keeps them on time.
GIL_SWITCH_INTERVAL_S = 0.0005
# [s] signal → zero torque and disarm: a few inner polls and one lock hand-off, with room
# for a loaded machine (measured ≈ 5 ms with both cores busy)
SIGNAL_STOP_BOUND_S = 0.25
# a closed terminal or ssh session (SIGHUP) and Ctrl-\\ (SIGQUIT) end a run as Ctrl-C does:
# by default either killed the process with the last torque still on the wheels, leaving
# the stop to the board's watchdog
SIGNAL_REASONS = {
    signal.SIGINT: "interrupted",
    signal.SIGTERM: "terminated",
    signal.SIGHUP: "hangup",
    signal.SIGQUIT: "quit",
}


@dataclass
class LiveStats:
    frames: int = 0
    frames_no_marker: int = 0
    frame_overruns: int = 0  # frames whose processing took longer than a frame period
    telemetry_ticks: int = 0
    inner_overruns: int = 0  # inner ticks later than two telemetry periods after the last
    # the longest the torque law went between two wheel-speed samples: a run whose figure is
    # far above the telemetry period was starved of the CPU (a busy machine), and tracks
    # accordingly
    max_tick_gap_s: float = 0.0
    max_frame_latency_s: float = 0.0  # capture → outer command
    # each frame's way, for summary.json's latency_ms (see app/summary.latency_summary),
    # and when its first command was computed (the viewer's time axis for the chain)
    latency_s: dict[str, list[float]] = field(
        default_factory=lambda: {
            "exposure_to_grab": [],
            "grab_to_pose": [],
            "pose_to_command": [],
            "t_command_s": [],
        }
    )
    path_check_s: list[float] = field(default_factory=list)  # how long each re-check took


class LiveRunner:
    """Runs one tracking session; see the module docstring."""

    def __init__(
        self,
        cfg: Config,
        path: ReferencePath,
        frames,
        link: MotorLink,
        perception: Perception,
        sink: Callable[[TickRecord], None] | None = None,
        on_frame: Callable[[Frame, FrameResult, float], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        truth: Callable[[], Pose | None] | None = None,
        on_start: Callable[[float], None] | None = None,
        path_check: Callable[[Frame], str] | None = None,
        excitation: Excitation | None = None,
    ) -> None:
        self.cfg = cfg
        self.frames = frames
        self.link = link
        self.perception = perception
        self.clock = clock
        self.on_frame = on_frame
        self.on_start = on_start  # told the loop's start time (a recording needs it)
        # why the path can no longer be trusted in this frame ("" when it can): called every
        # safety.path_check_period_s, after the frame's command is out
        self.path_check = path_check
        self._next_check_t = math.inf
        self.stats = LiveStats()
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._signalled: str | None = None  # the stop a signal asked for
        self._pose_waiting_since: float | None = None  # a pose no torque was computed with
        self._inner_error: BaseException | None = None  # what ended the torque loop
        self._wakeup: tuple[int, int, int] | None = None  # (read, write, previous) fds
        # the loop's tick records wait here and go to ``sink`` after the lock is released: a
        # sink that stalls (a log flush to a slow disk) held the lock, and with it every stop
        # the main thread could make, Ctrl-C's included, for as long as it stalled
        self._sink = sink
        self._records: deque[TickRecord] = deque()
        self.loop = TrackingLoop(
            cfg,
            path,
            link,
            sink=None if sink is None else self._records.append,
            truth=truth,
            excitation=excitation,
        )

    # ------------------------------------------------------------------ main thread
    def run(self, max_seconds: float | None = None) -> str:
        """Track until the loop stops (or ``max_seconds``); returns the stop reason."""
        period = 1.0 / self.cfg.rates.camera_hz
        old_handlers = self._install_signal_handlers()
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        inner = threading.Thread(target=self._inner, name="torque-loop", daemon=True)
        try:
            t0 = self.clock()
            with self._lock:
                self.loop.start(t0)
            check_period = self.cfg.safety.path_check_period_s
            if self.path_check is not None and check_period > 0:
                self._next_check_t = t0 + check_period
            if self.on_start is not None:
                self.on_start(t0)
            inner.start()
            while self.loop.running and self._signalled is None:
                frame = self.frames.read(timeout_s=period)
                now = self.clock()
                if self._signalled is not None:
                    break
                if max_seconds is not None and now - t0 >= max_seconds:
                    with self._lock:
                        self.loop.stop("duration")
                    break
                if frame is None:
                    with self._lock:
                        self.loop.supervise(now)
                    continue
                self._process(frame, period)
            if self._signalled is not None:
                self._stop(self._signalled)
            inner.join(timeout=1.0)
            if self._inner_error is not None:
                raise self._inner_error
        except KeyboardInterrupt:  # raised by code of ours, or with no handler installed
            self._stop("interrupted")
        except BaseException:
            self._stop("exception")
            raise
        finally:
            self._done.set()
            if inner.is_alive():
                inner.join(timeout=1.0)
            self._stop("ended")  # no-op if already stopped; always zero torque and disarm
            self._restore_wakeup()
            for signum, handler in old_handlers.items():
                signal.signal(signum, handler)
            sys.setswitchinterval(old_switch)
        return self.loop.stop_reason or "ended"

    def request_stop(self, reason: str) -> None:
        """Ask the run to stop (from a signal handler or another thread); never blocks."""
        if self._signalled is None:
            self._signalled = reason

    def _install_signal_handlers(self) -> dict[int, object]:
        if threading.current_thread() is not threading.main_thread():
            return {}  # signals can only be handled on the main thread

        def on_signal(signum: int, frame: FrameType | None) -> None:
            self.request_stop(SIGNAL_REASONS[signum])

        handlers = {signum: signal.signal(signum, on_signal) for signum in SIGNAL_REASONS}
        # Python runs a handler on the main thread between two bytecodes: not while that
        # thread is inside one long C call (an OpenCV function on a large frame), which let
        # a Ctrl-C wait for the call to end (0.9 s in a reproduction) with the torque loop
        # still driving. The C-level handler writes the signal's number to a wakeup fd at
        # once, and the torque thread reads it (_signal_from_wakeup).
        r, w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._wakeup = (r, w, signal.set_wakeup_fd(w, warn_on_full_buffer=False))
        return handlers

    def _restore_wakeup(self) -> None:
        if self._wakeup is None:
            return
        r, w, old = self._wakeup
        self._wakeup = None
        signal.set_wakeup_fd(old)
        os.close(r)
        os.close(w)

    def _signal_from_wakeup(self) -> None:
        """A signal's stop, read from the wakeup fd (see _install_signal_handlers)."""
        wakeup = self._wakeup
        if wakeup is None:
            return
        try:
            data = os.read(wakeup[0], 64)
        except (BlockingIOError, OSError):
            return
        for signum in data:
            reason = SIGNAL_REASONS.get(signum)  # Signals is an IntEnum: a byte finds it
            if reason is not None:
                self.request_stop(reason)

    def _process(self, frame: Frame, period: float) -> None:
        result = self.perception.locate(frame)
        t_pose = self.clock()
        with self._lock:
            t_cmd = self.clock()
            self.loop.on_frame(result.measurement, t_cmd)
            if result.measurement is not None:
                self._pose_waiting_since = t_cmd  # the inner thread times its first command
        s = self.stats
        s.frames += 1
        s.frames_no_marker += result.detection is None
        t_grab = frame.t_grab_s if math.isfinite(frame.t_grab_s) else frame.t_s
        s.max_frame_latency_s = max(s.max_frame_latency_s, t_cmd - frame.t_s)
        s.frame_overruns += t_cmd - t_grab > period  # processing, not the camera, was late
        if result.measurement is not None:
            s.latency_s["exposure_to_grab"].append(t_grab - frame.t_s)
            s.latency_s["grab_to_pose"].append(t_pose - t_grab)
        if self.on_frame is not None:
            self.on_frame(frame, result, t_cmd)
        if t_cmd >= self._next_check_t and self.path_check is not None:
            self._check_path(frame, t_cmd)

    def _check_path(self, frame: Frame, t_cmd: float) -> None:
        """The path against this frame (DESIGN.md: detect once, re-check periodically). It
        runs after the frame's command went out, and takes a few ms of the frame period."""
        self._next_check_t = t_cmd + self.cfg.safety.path_check_period_s
        t0 = self.clock()
        problem = self.path_check(frame)
        self.stats.path_check_s.append(self.clock() - t0)
        if problem:
            with self._lock:
                self.loop.stop("path_moved", problem)

    def _stop(self, reason: str) -> None:
        with self._lock:
            self.loop.stop(reason)

    # ------------------------------------------------------------------ inner thread
    def _inner(self) -> None:
        """The torque loop; an exception in it (the log's disk full, a link error) stops the
        robot at once and is raised again by ``run`` on the main thread. Before, the thread
        died with a traceback, the torque it had just sent stayed on until the telemetry
        limit stopped the run, and the run ended as if the board had gone quiet."""
        try:
            self._torque_loop()
        except BaseException as exc:
            self._inner_error = exc
            self._stop("exception")

    def _torque_loop(self) -> None:
        tel_period = 1.0 / self.cfg.rates.telemetry_hz
        last_rx: float | None = None
        last_tick = self.clock()
        while not self._done.is_set():
            tel = self.link.telemetry()
            self._signal_from_wakeup()
            with self._lock:
                # the time is read inside the lock, so the log's order of frames and ticks by
                # time is the order they ran in, which a replay follows
                now = self.clock()
                if self._signalled is not None:
                    self.loop.stop(self._signalled)
                if not self.loop.running:
                    if self.stats.telemetry_ticks:
                        # the wait that ended the run counts too (a telemetry_stale stop)
                        gap = now - last_tick
                        self.stats.max_tick_gap_s = max(self.stats.max_tick_gap_s, gap)
                    return
                if tel is not None and tel.received_t_s != last_rx:
                    last_rx = tel.received_t_s
                    self.loop.on_telemetry(tel, now)
                    if self._pose_waiting_since is not None:
                        waited = now - self._pose_waiting_since
                        self.stats.latency_s["pose_to_command"].append(waited)
                        self.stats.latency_s["t_command_s"].append(now)
                        self._pose_waiting_since = None
                    if self.stats.telemetry_ticks:  # not the wait for the first sample
                        gap = now - last_tick
                        self.stats.max_tick_gap_s = max(self.stats.max_tick_gap_s, gap)
                    self.stats.telemetry_ticks += 1
                    self.stats.inner_overruns += now - last_tick > 2.0 * tel_period
                    last_tick = now
                else:
                    self.loop.supervise(now)
            while self._records:
                assert self._sink is not None
                self._sink(self._records.popleft())
            time.sleep(INNER_POLL_S)
