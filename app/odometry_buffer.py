"""The loop's short record of wheel odometry, for carrying camera poses to the present.

Holds the twist of every wheel-speed report of the last ``horizon_s`` seconds; the pure
propagation itself is control/odometry.py. Every way the record cannot answer — a pose
captured before the oldest report kept, a gap in the reports, time going backwards — is an
``OdometryError``, never a silently wrong pose.
"""

from __future__ import annotations

from collections import deque

from wmrtrack.control.odometry import OdometryError, TwistSample, propagate
from wmrtrack.control.types import Pose, Twist


class OdometryBuffer:
    """Wheel twists of the last ``horizon_s`` seconds [s]; gaps over ``max_gap_s`` [s] are
    refused when a propagation would cross them."""

    def __init__(self, horizon_s: float, max_gap_s: float) -> None:
        if not (horizon_s > 0 and max_gap_s > 0):
            raise ValueError("horizon_s and max_gap_s must be > 0")
        self.horizon_s = horizon_s
        self.max_gap_s = max_gap_s
        self._samples: deque[TwistSample] = deque()

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def oldest_t_s(self) -> float | None:
        return self._samples[0].t_s if self._samples else None

    def hold_still_before(self, t_s: float) -> None:
        """Start the record: the robot stood still over the whole horizon before ``t_s``
        (it was not armed), so poses captured then are carried without motion."""
        self._samples.clear()
        self._samples.append(TwistSample(t_s - self.horizon_s, Twist(0.0, 0.0), reported=False))

    def add(self, t_s: float, twist: Twist) -> None:
        """Record the twist reported at ``t_s``; raises OdometryError if time went back."""
        if self._samples and t_s < self._samples[-1].t_s:
            raise OdometryError(
                f"wheel report at {t_s:.4f} s is older than the last one "
                f"({self._samples[-1].t_s:.4f} s): time went backwards"
            )
        self._samples.append(TwistSample(t_s, twist))
        # keep the newest report at or before the horizon: it holds into the horizon
        while len(self._samples) > 1 and self._samples[1].t_s <= t_s - self.horizon_s:
            self._samples.popleft()

    def predict(self, pose: Pose, t_capture_s: float, t_now_s: float) -> Pose:
        """``pose`` (captured at ``t_capture_s``) carried to ``t_now_s``."""
        if self._samples and t_capture_s < self._samples[0].t_s:
            raise OdometryError(
                f"pose captured at {t_capture_s:.4f} s is older than the wheel record "
                f"(from {self._samples[0].t_s:.4f} s, {self.horizon_s:g} s kept)"
            )
        # only the reports from the capture on matter: walk back from the newest (a pose is
        # a few dozen reports old) instead of handing over the whole horizon every tick
        start = len(self._samples) - 1
        while start > 0 and self._samples[start].t_s > t_capture_s:
            start -= 1
        tail = [self._samples[i] for i in range(start, len(self._samples))]
        return propagate(pose, t_capture_s, t_now_s, tail, self.max_gap_s)

    def clear(self) -> None:
        self._samples.clear()
