"""Value types shared by the control core. All SI: m, s, rad."""

from __future__ import annotations

import math
from dataclasses import dataclass


def wrap_angle(a_rad: float) -> float:
    """Wrap an angle to (-π, π]."""
    w = math.fmod(a_rad + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


@dataclass(frozen=True)
class Pose:
    """Robot pose: axle midpoint P_o (x, y) [m] and heading φ [rad] from +x, CCW."""

    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True)
class Twist:
    """Body velocities: linear v [m/s] of P_o along the heading, angular ω [rad/s]."""

    v_mps: float
    omega_radps: float


@dataclass(frozen=True)
class WheelSpeeds:
    """Wheel angular speeds [rad/s], positive rolling forward."""

    right_radps: float
    left_radps: float


@dataclass(frozen=True)
class Torques:
    """Wheel torques [N·m], positive driving forward."""

    right_nm: float
    left_nm: float


@dataclass(frozen=True)
class ReferenceState:
    """The moving reference point R of eq. 14/17.

    ``speed_mps`` is v_r, ``omega_radps`` is ω_r = v_r·κ, ``accel_mps2`` is v̇_r and
    ``omega_dot_radps2`` is ω̇_r (both zero at constant speed on a line or an arc).

    ``heading_lag_rad`` is e₃*, the heading lag of the body behind the tangent that keeps P on
    the path (control/heading_lag.py), with its first and second time derivatives; all zero
    (eq. 23 as published) unless the reference was given the lag.
    """

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float
    omega_radps: float
    accel_mps2: float = 0.0
    omega_dot_radps2: float = 0.0
    s_m: float = 0.0
    curvature_1pm: float = 0.0
    at_end: bool = False
    heading_lag_rad: float = 0.0
    heading_lag_rate_radps: float = 0.0
    heading_lag_accel_radps2: float = 0.0


@dataclass(frozen=True)
class TrackingError:
    """e1 (along the heading) [m], e2 (lateral) [m], e3 (heading) [rad] of eq. 19."""

    e1_m: float
    e2_m: float
    e3_rad: float


@dataclass(frozen=True)
class Gains:
    """Controller gains of eq. 23 and eq. 25 (paper defaults)."""

    k1: float = 0.5  # [1/s]    longitudinal error gain, eq. 23
    k2: float = 1000.0  # [1/m^2]  lateral error gain, eq. 23
    k3: float = 0.05  # [1/s]    heading error gain, eq. 23
    k4: float = 50.0  # [1/s]    velocity error gain, eq. 25

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "k3", "k4"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"gain {name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class Limits:
    """Actuation limits: |v| ≤ v_max, |ω| ≤ ω_max (eq. 6), |τ| ≤ τ_max per wheel."""

    v_max_mps: float = 0.5
    omega_max_radps: float = 3.0
    torque_max_nm: float = 2.0

    def __post_init__(self) -> None:
        for name in ("v_max_mps", "omega_max_radps", "torque_max_nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"limit {name} must be a positive finite number, got {value!r}")
