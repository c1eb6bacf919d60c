"""Simulated robot: the full reduced dynamics of eq. 9 with the unicycle kinematics of eq. 6.

State (x, y, φ, v, ω), integrated by fixed-step RK4 (default 1 kHz) with the wheel torques
held over each step (zero-order hold, as a motor driver would apply them). Optional viscous
friction, a constant torque disturbance and a plant whose parameters differ from the
controller's model (see RobotParams.scaled) make the simulation less kind than the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from wmrtrack.control.laws import forward_dynamics, wheel_speeds_from_twist
from wmrtrack.control.model import RobotParams
from wmrtrack.control.types import Pose, Torques, Twist, WheelSpeeds


@dataclass(frozen=True)
class PlantConfig:
    """What the simulated robot is made of, beyond its nominal parameters."""

    params: RobotParams = field(default_factory=RobotParams)
    viscous_v_nspm: float = 0.0  # [N/(m/s)]     linear viscous friction
    viscous_omega_nmsprad: float = 0.0  # [N·m/(rad/s)] yaw viscous friction
    disturbance_force_n: float = 0.0  # [N]   constant generalised force disturbance
    disturbance_moment_nm: float = 0.0  # [N·m] constant yaw moment disturbance
    motor_torque_max_nm: float = 5.0  # [N·m] what the motors can deliver per wheel
    step_s: float = 1e-3  # [s] integration step (≥ 1 kHz)


@dataclass
class PlantState:
    x_m: float
    y_m: float
    heading_rad: float
    v_mps: float = 0.0
    omega_radps: float = 0.0


class RobotPlant:
    """The robot's body. ``advance(dt)`` integrates with the torques last applied."""

    def __init__(self, config: PlantConfig, start: Pose, twist: Twist | None = None) -> None:
        self.config = config
        twist = twist or Twist(0.0, 0.0)
        self.state = PlantState(
            start.x_m, start.y_m, start.heading_rad, twist.v_mps, twist.omega_radps
        )
        self._tau = Torques(0.0, 0.0)
        self.t_s = 0.0

    def apply_torque(self, tau: Torques) -> None:
        lim = self.config.motor_torque_max_nm
        self._tau = Torques(
            max(-lim, min(lim, tau.right_nm)) if math.isfinite(tau.right_nm) else 0.0,
            max(-lim, min(lim, tau.left_nm)) if math.isfinite(tau.left_nm) else 0.0,
        )

    @property
    def torque(self) -> Torques:
        return self._tau

    @property
    def pose(self) -> Pose:
        return Pose(self.state.x_m, self.state.y_m, self.state.heading_rad)

    @property
    def twist(self) -> Twist:
        return Twist(self.state.v_mps, self.state.omega_radps)

    @property
    def wheel_speeds(self) -> WheelSpeeds:
        return wheel_speeds_from_twist(self.twist, self.config.params)

    def _deriv(self, s: tuple[float, float, float, float, float]) -> tuple[float, ...]:
        _, _, th, v, w = s
        c = self.config
        acc = forward_dynamics(
            self._tau,
            Twist(v, w),
            c.params,
            friction=(c.viscous_v_nspm * v, c.viscous_omega_nmsprad * w),
            disturbance=(c.disturbance_force_n, c.disturbance_moment_nm),
        )
        return (v * math.cos(th), v * math.sin(th), w, acc.v_mps, acc.omega_radps)

    def advance(self, dt_s: float) -> None:
        """Integrate dt_s forward in fixed RK4 steps of at most ``step_s``."""
        n = max(1, math.ceil(dt_s / self.config.step_s - 1e-9))
        h = dt_s / n
        st = self.state
        y = (st.x_m, st.y_m, st.heading_rad, st.v_mps, st.omega_radps)
        for _ in range(n):
            k1 = self._deriv(y)
            k2 = self._deriv(tuple(a + 0.5 * h * b for a, b in zip(y, k1, strict=True)))
            k3 = self._deriv(tuple(a + 0.5 * h * b for a, b in zip(y, k2, strict=True)))
            k4 = self._deriv(tuple(a + h * b for a, b in zip(y, k3, strict=True)))
            y = tuple(
                a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
            )
        self.state = PlantState(*y)
        self.t_s += dt_s
