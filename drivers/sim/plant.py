"""Simulated robot: the full reduced dynamics of eq. 9 with the unicycle kinematics of eq. 6.

State (x, y, φ, v, ω), integrated by fixed-step RK4 (default 1 kHz) with the wheel torques
held over each step (zero-order hold, as a motor driver would apply them). Optional viscous
friction, a constant torque disturbance and a plant whose parameters differ from the
controller's model (see RobotParams.scaled) make the simulation less kind than the paper's.

Odometry is imperfect on a real robot, so the wheels here may differ from the model the
controller believes: each wheel's radius and the half-axle length off by a fraction, and
the wheels slipping (a random, slowly varying fraction of their rolling speed). These
change only what the wheels report (their angles and speeds); the body moves by eq. 9 with
the nominal parameters, so every error shows up as a difference between the body's motion
and the odometry, which is what delay compensation has to live with.
"""

from __future__ import annotations

import math
import random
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
    wheel_radius_error_right: float = 0.0  # true radius = nominal·(1 + this)
    wheel_radius_error_left: float = 0.0
    half_axle_error: float = 0.0  # true half axle = nominal·(1 + this)
    wheel_slip_noise: float = 0.0  # std-dev of each wheel's slip, a fraction of its speed
    slip_correlation_s: float = 0.05  # [s] how long a slip lasts (Ornstein–Uhlenbeck)
    seed: int = 0  # of the slip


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
        p = config.params
        self._r_right = p.radius_right_m * (1.0 + config.wheel_radius_error_right)
        self._r_left = p.radius_left_m * (1.0 + config.wheel_radius_error_left)
        self._b = p.half_axle_m * (1.0 + config.half_axle_error)
        self._angles = [0.0, 0.0]  # wheel angles (right, left) [rad], as the encoders see them
        self._slip = [0.0, 0.0]
        self._rng = random.Random(config.seed)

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
        """The wheels' true speeds [rad/s]: the body's twist through the true wheel geometry
        (eq. 18 with the true r, b), with slip."""
        if not self._has_odometry_errors:
            return wheel_speeds_from_twist(self.twist, self.config.params)
        r, lft = self._rolling_speeds(self.state.v_mps, self.state.omega_radps)
        return WheelSpeeds(r, lft)

    @property
    def wheel_angles_rad(self) -> tuple[float, float]:
        """How far each wheel (right, left) has turned since the start [rad]."""
        return self._angles[0], self._angles[1]

    @property
    def _has_odometry_errors(self) -> bool:
        c = self.config
        return bool(
            c.wheel_radius_error_right
            or c.wheel_radius_error_left
            or c.half_axle_error
            or c.wheel_slip_noise
        )

    def _rolling_speeds(self, v: float, w: float) -> tuple[float, float]:
        return (
            (v + self._b * w) / self._r_right * (1.0 + self._slip[0]),
            (v - self._b * w) / self._r_left * (1.0 + self._slip[1]),
        )

    def _advance_wheels(self, v: float, w: float, h: float) -> None:
        """Wheel angles over one step at the step's mean twist; the slip evolves."""
        c = self.config
        if c.wheel_slip_noise:
            # Ornstein–Uhlenbeck, sampled exactly: stationary std-dev wheel_slip_noise
            a = math.exp(-h / c.slip_correlation_s)
            kick = c.wheel_slip_noise * math.sqrt(1.0 - a * a)
            self._slip = [a * s + kick * self._rng.gauss(0.0, 1.0) for s in self._slip]
        r, lft = self._rolling_speeds(v, w)
        self._angles[0] += r * h
        self._angles[1] += lft * h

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
            v0, w0 = v, w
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
            self._advance_wheels(0.5 * (v0 + v), 0.5 * (w0 + w), h)
        self.state = PlantState(x, y, th, v, w)
        self.t_s += dt_s
