"""The moving reference point R (eq. 14, 17).

R starts at the beginning of the path and moves at v_r. So that the robot comes to rest at
the end instead of being asked for a speed step, R brakes at a constant deceleration to stop
exactly at the path end. R's motion depends on time only — not on the robot — so its state
is a closed-form function of the time since start, with no hidden integrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmrtrack.control.path import ReferencePath
from wmrtrack.control.types import ReferenceState


@dataclass(frozen=True)
class SpeedProfile:
    """Cruise at ``speed_mps`` (v_r), brake at ``decel_mps2`` to stop at the path end."""

    speed_mps: float = 0.1
    decel_mps2: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise ValueError(f"reference speed must be > 0, got {self.speed_mps!r}")
        if not (math.isfinite(self.decel_mps2) and self.decel_mps2 > 0):
            raise ValueError(f"reference deceleration must be > 0, got {self.decel_mps2!r}")


def arc_length_at(t_s: float, length_m: float, profile: SpeedProfile) -> tuple[float, float, float]:
    """(s, ṡ, s̈) of R at time t_s after the start, for a path of ``length_m``."""
    v, a = profile.speed_mps, profile.decel_mps2
    if t_s <= 0.0:
        return 0.0, v, 0.0
    brake_len = min(v * v / (2.0 * a), length_m)
    v0 = math.sqrt(2.0 * a * brake_len)  # = v unless the path is shorter than the braking
    t_brake = (length_m - brake_len) / v
    if t_s < t_brake:
        return v * t_s, v, 0.0
    tau = t_s - t_brake
    t_stop = v0 / a
    if tau >= t_stop:
        return length_m, 0.0, 0.0
    return length_m - brake_len + v0 * tau - 0.5 * a * tau * tau, v0 - a * tau, -a


def time_to_stop(length_m: float, profile: SpeedProfile) -> float:
    """When R comes to rest at the end of a path of ``length_m`` [s after the start]."""
    v, a = profile.speed_mps, profile.decel_mps2
    brake_len = min(v * v / (2.0 * a), length_m)
    return (length_m - brake_len) / v + math.sqrt(2.0 * a * brake_len) / a


def reference_at(path: ReferencePath, profile: SpeedProfile, t_s: float) -> ReferenceState:
    """State of R at time t_s since the start: q_r, v_r, ω_r = v_r κ (eq. 17), and rates."""
    s, s_dot, s_ddot = arc_length_at(t_s, path.length_m, profile)
    p = path.at(s)
    return ReferenceState(
        x_m=p.x_m,
        y_m=p.y_m,
        heading_rad=p.heading_rad,
        speed_mps=s_dot,
        omega_radps=s_dot * p.curvature_1pm,
        accel_mps2=s_ddot,
        omega_dot_radps2=s_ddot * p.curvature_1pm,
        s_m=s,
        curvature_1pm=p.curvature_1pm,
        at_end=s >= path.length_m,
    )
