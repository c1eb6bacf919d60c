"""The synthetic camera on wall time, for `wmrtrack run --camera synthetic`: frames exposed at
the configured rate, drawn with the robot where ``pose_source`` says it was at the exposure,
and handed out a camera latency later (± jitter, some dropped), like a USB webcam. Each
frame is dated as a live camera dates it: its arrival minus the latency the loop assumes."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable

from wmrtrack.control.types import Pose, Twist
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

# t → the robot's (t, pose, twist) at or just before t, or None
PoseSource = Callable[[float], tuple[float, Pose, Twist] | None]


class PacedSyntheticCamera:
    """A FrameSource like a real camera: frame i is due at t0 + i/fps; a frame that is late
    by more than a period is skipped (dropped), as a camera drops frames nobody reads."""

    def __init__(
        self,
        scene: SyntheticScene,
        pose_source: PoseSource,
        fps: float = 30.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        drop: float = 0.0,
        assumed_latency_s: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        if not (latency_s >= 0.0 and jitter_s >= 0.0 and 0.0 <= drop < 1.0):
            raise ValueError("need latency_s ≥ 0, jitter_s ≥ 0 and 0 ≤ drop < 1")
        self.latency_s, self.jitter_s, self.drop = latency_s, jitter_s, drop
        self.assumed_latency_s = assumed_latency_s
        self._rng = random.Random(seed)
        self.scene = scene
        self.pose_source = pose_source
        self.fps = fps
        self.clock = clock
        self.sleep = sleep
        self.dropped = 0
        self._t0 = clock()
        self._index = 0
        self._due: float | None = None  # arrival of frame _index, drawn once
        self._closed = False

    def read(self, timeout_s: float | None = None) -> Frame | None:
        if self._closed:
            return None
        if self._due is None:
            self._due = self._arrival(self._index)
        due = self._due
        now = self.clock()
        if due > now:
            wait = due - now if timeout_s is None else min(due - now, timeout_s)
            self.sleep(wait)
            if self.clock() < due - 1e-4:
                return None  # the timeout came first
        elif now - due > 1.0 / self.fps:
            # nobody read for more than a period: the camera overwrote those frames
            skip = max(0, math.floor((now - self.latency_s - self._t0) * self.fps) - self._index)
            self.dropped += skip
            self._index += skip
        exposure = self._t0 + self._index / self.fps
        arrival = self.clock()
        self._index += 1
        self._due = None
        if self._rng.random() < self.drop:
            self.dropped += 1
            return None  # lost on the way, as a USB frame with a bad packet
        state = self.pose_source(exposure)
        pose, twist = (state[1], state[2]) if state is not None else (None, None)
        image, truth = self.scene.render(pose, exposure, twist)
        return Frame(
            image=image,
            t_s=arrival - self.assumed_latency_s,
            index=self._index - 1,
            truth=truth,
            t_grab_s=arrival,
        )

    def _arrival(self, index: int) -> float:
        """When frame ``index`` reaches the reader: exposure + latency ± jitter."""
        jitter = self.jitter_s * self._rng.uniform(-1.0, 1.0)
        return self._t0 + index / self.fps + max(0.0, self.latency_s + jitter)

    def close(self) -> None:
        self._closed = True
