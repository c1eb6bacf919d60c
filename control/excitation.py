"""Excitation for identification: a bounded multi-sine torque on top of a hold law.

To measure eq. 9's parameters the wheels must accelerate both ways, together (m) and
against each other (I), and reverse (Coulomb friction), while the robot stays in a small
clear area. The torque per wheel is

    τ_R = τ_hold,R + c(t) + δ(t),   τ_L = τ_hold,L + c(t) − δ(t)

with c (common mode: drives v) and δ (differential: drives ω) sums of sines at disjoint
frequencies (so that the two are uncorrelated), random phases from a seed, each clipped to
half the excitation amplitude, so |τ − τ_hold| ≤ amplitude per wheel. The hold law is a slow
proportional pull of point P back to where it started and of the heading back to the
start's, through the computed-torque law (eq. 11–12) with the configured model: slow enough
(bandwidth below the lowest excitation frequency) not to cancel the excitation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmrtrack.control.laws import computed_torque, tracking_point
from wmrtrack.control.model import RobotParams
from wmrtrack.control.types import Pose, Torques, Twist, wrap_angle

# [Hz] the excitation's band: above the hold law's bandwidth, below what the 30 Hz camera
# and the acceleration filter of `identify` resolve
# and low enough that 0.3 N·m moves the robot by centimetres (displacement ∝ 1/f²), which
# the odometry-geometry fit needs
COMMON_HZ = (0.2, 0.35, 0.55, 0.8, 1.15, 1.6)
DIFFERENTIAL_HZ = (0.25, 0.45, 0.7, 1.0, 1.4, 1.9)
HOLD_POSITION_PER_S = 0.4  # [1/s] P's along-heading error → forward speed
HOLD_HEADING_PER_S = 0.4  # [1/s] heading error → turn rate
HOLD_SPEED_PER_S = 1.5  # [1/s] speed error → acceleration (k₄ of the hold law)


@dataclass(frozen=True)
class Excitation:
    """What `--excite` asks for: ``seconds`` of torque up to ``torque_nm`` per wheel, the
    run stopped when P leaves ``radius_m`` around its start; ``seed`` draws the phases."""

    seconds: float = 30.0
    torque_nm: float = 0.3
    radius_m: float = 0.5
    seed: int = 0


@dataclass(frozen=True)
class MultiSine:
    """Phases [rad] of the common and differential components, and their amplitude [N·m]."""

    common_phase_rad: tuple[float, ...]
    differential_phase_rad: tuple[float, ...]
    amplitude_nm: float

    @classmethod
    def from_excitation(cls, e: Excitation) -> MultiSine:
        rng = np.random.default_rng([e.seed, 15])
        common = tuple(float(x) for x in rng.uniform(0.0, 2.0 * math.pi, len(COMMON_HZ)))
        diff = tuple(float(x) for x in rng.uniform(0.0, 2.0 * math.pi, len(DIFFERENTIAL_HZ)))
        return cls(common, diff, e.torque_nm)


def _clipped_sum(t_s: float, freqs: tuple[float, ...], phases: tuple[float, ...], peak: float):
    # each sum has RMS peak/2 and is clipped at ±peak: seldom touched, never exceeded
    a = peak / 2.0 / math.sqrt(0.5 * len(freqs))
    s = sum(a * math.sin(2.0 * math.pi * f * t_s + p) for f, p in zip(freqs, phases, strict=True))
    return max(-peak, min(peak, s))


def excitation_torque(t_s: float, ms: MultiSine) -> Torques:
    """The multi-sine torque at ``t_s`` after the excitation began (module docstring)."""
    half = 0.5 * ms.amplitude_nm
    c = _clipped_sum(t_s, COMMON_HZ, ms.common_phase_rad, half)
    d = _clipped_sum(t_s, DIFFERENTIAL_HZ, ms.differential_phase_rad, half)
    return Torques(c + d, c - d)


def hold_torque(pose: Pose, start: Pose, twist: Twist, params: RobotParams) -> Torques:
    """The slow pull of P back to its start (eq. 15) and of the heading back to the start's,
    through the computed-torque law of eq. 11–12 (module docstring)."""
    d = params.point_offset_m
    xp, yp = tracking_point(pose, d)
    x0, y0 = tracking_point(start, d)
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    along = c * (x0 - xp) + s * (y0 - yp)  # P's error along the heading (e₁ of eq. 19)
    v_want = HOLD_POSITION_PER_S * along
    w_want = HOLD_HEADING_PER_S * wrap_angle(start.heading_rad - pose.heading_rad)
    u = Twist(
        HOLD_SPEED_PER_S * (v_want - twist.v_mps), HOLD_SPEED_PER_S * (w_want - twist.omega_radps)
    )
    return computed_torque(u, twist, params)


def distance_from_start_m(pose: Pose, start: Pose, d_m: float) -> float:
    """How far P (eq. 15) is from where it started [m]."""
    xp, yp = tracking_point(pose, d_m)
    x0, y0 = tracking_point(start, d_m)
    return math.hypot(xp - x0, yp - y0)
