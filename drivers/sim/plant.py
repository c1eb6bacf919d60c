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
from wmrtrack.control.model import ReducedDynamics, RobotParams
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
        self._dyn = ReducedDynamics.from_params(config.params)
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

    def _deriv(self, th: float, v: float, w: float) -> tuple[float, float, float, float, float]:
        """State derivative: unicycle kinematics of eq. 6 (ẋ = v cos φ, ẏ = v sin φ, φ̇ = ω)
        and the dynamics of eq. 9 (:func:`forward_dynamics`). Plain floats: this runs four
        times per simulated millisecond."""
        c = self.config
        dv, dw = forward_dynamics(
            self._tau.right_nm,
            self._tau.left_nm,
            v,
            w,
            self._dyn,
            c.viscous_v_nspm * v + c.disturbance_force_n,
            c.viscous_omega_nmsprad * w + c.disturbance_moment_nm,
        )
        return v * math.cos(th), v * math.sin(th), w, dv, dw

    def advance(self, dt_s: float) -> None:
        """Integrate dt_s forward in fixed RK4 steps of at most ``step_s``."""
        n = max(1, math.ceil(dt_s / self.config.step_s - 1e-9))
        h = dt_s / n
        st = self.state
        x, y, th, v, w = st.x_m, st.y_m, st.heading_rad, st.v_mps, st.omega_radps
        f = self._deriv
        for _ in range(n):
            a1, b1, c1, d1, e1 = f(th, v, w)
            a2, b2, c2, d2, e2 = f(th + 0.5 * h * c1, v + 0.5 * h * d1, w + 0.5 * h * e1)
            a3, b3, c3, d3, e3 = f(th + 0.5 * h * c2, v + 0.5 * h * d2, w + 0.5 * h * e2)
            a4, b4, c4, d4, e4 = f(th + h * c3, v + h * d3, w + h * e3)
            k = h / 6.0
            x += k * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            y += k * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            th += k * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
            v += k * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            w += k * (e1 + 2.0 * e2 + 2.0 * e3 + e4)
        self.state = PlantState(x, y, th, v, w)
        self.t_s += dt_s
