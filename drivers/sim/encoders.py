"""Quadrature encoders as a board reads them: whole counts, speed = counts per period.

A real board does not know its wheels' speeds; it counts encoder edges and divides the
counts gained since the last report by the time since it. With N counts per revolution the
speed it reports is quantised to 2π/(N·Δt) — 1.23 rad/s at N = 1024 and 200 Hz, about a
third of the wheel speed at 0.1 m/s.
"""

from __future__ import annotations

import math
from collections import deque

from wmrtrack.control.types import WheelSpeeds


class EncoderReadout:
    """Wheel speeds from the count difference since an earlier readout."""

    def __init__(self, counts_per_rev: int) -> None:
        if counts_per_rev < 1:
            raise ValueError(f"encoder counts per revolution must be ≥ 1, got {counts_per_rev}")
        self.counts_per_rev = counts_per_rev
        self._history: deque[tuple[int, int, float]] = deque(maxlen=4)

    def counts(self, angle_rad: float) -> int:
        return math.floor(angle_rad * self.counts_per_rev / (2.0 * math.pi))

    def read(
        self, angles_rad: tuple[float, float], t_s: float, min_interval_s: float = 0.0
    ) -> WheelSpeeds:
        """The speeds a board reports at ``t_s`` for wheel angles (right, left) [rad]: over
        the interval since the newest earlier readout at least ``min_interval_s`` old (the
        oldest kept when none is), since whole counts over a short interval are mostly
        quantisation."""
        now = (self.counts(angles_rad[0]), self.counts(angles_rad[1]), t_s)
        base = next((r for r in reversed(self._history) if t_s - r[2] >= min_interval_s), None)
        if base is None and self._history:
            base = self._history[0]
        self._history.append(now)
        if base is None or t_s <= base[2]:
            return WheelSpeeds(0.0, 0.0)  # no interval yet: nothing measured
        per_count = 2.0 * math.pi / self.counts_per_rev / (t_s - base[2])
        return WheelSpeeds((now[0] - base[0]) * per_count, (now[1] - base[1]) * per_count)
