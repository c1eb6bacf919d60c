"""The robot's twist as the inner law needs it: smooth, without the encoders' quantisation.

A board reports each wheel's speed as encoder counts per telemetry period. With 1024
counts per revolution at 200 Hz one count is 1.23 rad/s, a third of the wheel speed at
v_r = 0.1 m/s: the raw figure flickers between neighbouring counts, and the velocity law
(k₄ = 50 s⁻¹) turns that flicker into torque chatter (≈ 0.2 N·m RMS against a steady need of
≈ 0.07 N·m). A plain low-pass that removes it lags the velocity loop. This observer instead
predicts the twist from the torque it knows was applied, through the model the torque law
inverts (eq. 9), and corrects the prediction towards each measurement with a first-order
gain of bandwidth ``cutoff_hz``: the model carries the fast changes, the measurements the
slow truth, so a low bandwidth smooths without lag. Measured in benchmarks/bench_latency.py.
"""

from __future__ import annotations

import math

from wmrtrack.control.laws import forward_dynamics
from wmrtrack.control.model import ReducedDynamics, RobotParams
from wmrtrack.control.types import Torques, Twist


class TwistObserver:
    """Model-predicted, measurement-corrected (v, ω); ``cutoff_hz`` 0 passes measurements
    through unchanged."""

    def __init__(self, params: RobotParams, cutoff_hz: float) -> None:
        if not (math.isfinite(cutoff_hz) and cutoff_hz >= 0.0):
            raise ValueError(f"wheel speed cutoff must be ≥ 0 Hz, got {cutoff_hz}")
        self.cutoff_hz = cutoff_hz
        self._dyn = ReducedDynamics.from_params(params)
        self._state: Twist | None = None
        self._t_s = 0.0

    def update(self, measured: Twist, t_s: float, applied: Torques) -> Twist:
        """The estimate after ``measured`` (from wheel speeds, eq. 18) taken at ``t_s``, with
        ``applied`` the torque held on the wheels since the previous update."""
        if self.cutoff_hz == 0.0 or self._state is None:
            self._state, self._t_s = measured, t_s
            return measured
        dt = max(0.0, t_s - self._t_s)
        x = self._state
        dv, dw = forward_dynamics(
            applied.right_nm, applied.left_nm, x.v_mps, x.omega_radps, self._dyn
        )
        v, w = x.v_mps + dt * dv, x.omega_radps + dt * dw
        k = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
        self._state = Twist(v + k * (measured.v_mps - v), w + k * (measured.omega_radps - w))
        self._t_s = t_s
        return self._state
