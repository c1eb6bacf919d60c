"""Wheel speeds as the inner law needs them: smooth, without the encoders' quantisation.

A board reports each wheel's speed as encoder counts per telemetry period. With 1024
counts per revolution at 200 Hz one count is 1.23 rad/s, a third of the wheel speed at
v_r = 0.1 m/s: the raw figure flickers between neighbouring counts, and the velocity law
(k₄ = 50 s⁻¹) would turn that flicker into torque chatter. A first-order low-pass, exact
for the actual sample spacing, smooths it; its cutoff trades that chatter against the lag
the velocity loop sees (measured in benchmarks/bench_latency.py).
"""

from __future__ import annotations

import math

from wmrtrack.control.types import WheelSpeeds


class WheelSpeedFilter:
    """First-order low-pass per wheel at ``cutoff_hz`` [Hz]; 0 passes the samples through."""

    def __init__(self, cutoff_hz: float) -> None:
        if not (math.isfinite(cutoff_hz) and cutoff_hz >= 0.0):
            raise ValueError(f"wheel speed cutoff must be ≥ 0 Hz, got {cutoff_hz}")
        self.cutoff_hz = cutoff_hz
        self._state: WheelSpeeds | None = None
        self._t_s = 0.0

    def update(self, raw: WheelSpeeds, t_s: float) -> WheelSpeeds:
        """The filtered speeds after the sample ``raw`` taken at ``t_s`` [s]."""
        if self.cutoff_hz == 0.0 or self._state is None:
            self._state, self._t_s = raw, t_s
            return raw
        dt = max(0.0, t_s - self._t_s)
        a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
        y = self._state
        self._state = WheelSpeeds(
            y.right_radps + a * (raw.right_radps - y.right_radps),
            y.left_radps + a * (raw.left_radps - y.left_radps),
        )
        self._t_s = t_s
        return self._state
