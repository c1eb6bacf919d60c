"""The synthetic camera on wall time, for `wmrtrack run --camera synthetic`: frames at the
configured rate, rendered with the robot wherever ``pose_source`` says it is now."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from wmrtrack.control.types import Pose, Twist
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

PoseSource = Callable[[], tuple[float, Pose, Twist] | None]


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
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        self.scene = scene
        self.pose_source = pose_source
        self.fps = fps
        self.clock = clock
        self.sleep = sleep
        self.dropped = 0
        self._t0 = clock()
        self._index = 0
        self._closed = False

    def read(self, timeout_s: float | None = None) -> Frame | None:
        if self._closed:
            return None
        due = self._t0 + self._index / self.fps
        now = self.clock()
        if due > now:
            wait = due - now if timeout_s is None else min(due - now, timeout_s)
            self.sleep(wait)
            if self.clock() < due - 1e-4:
                return None  # the timeout came first
        elif now - due > 1.0 / self.fps:
            skip = math.floor((now - self._t0) * self.fps) - self._index
            self.dropped += skip
            self._index += skip
        state = self.pose_source()
        pose, twist = (state[1], state[2]) if state is not None else (None, None)
        t_capture = self.clock()
        image, truth = self.scene.render(pose, t_capture, twist)
        frame = Frame(image=image, t_s=t_capture, index=self._index, truth=truth)
        self._index += 1
        return frame

    def close(self) -> None:
        self._closed = True
