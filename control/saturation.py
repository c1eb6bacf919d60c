"""Actuation limits and the last guard before anything reaches a motor."""

from __future__ import annotations

import math

from wmrtrack.control.types import Limits, Torques, Twist


def clamp(value: float, limit: float) -> float:
    """Clamp to [−limit, limit]; a non-finite value becomes 0."""
    if not math.isfinite(value):
        return 0.0
    return max(-limit, min(limit, value))


def limit_twist(cmd: Twist, limits: Limits) -> Twist:
    """|v_p| ≤ v_max and |ω_p| ≤ ω_max (eq. 6); non-finite components become 0."""
    return Twist(clamp(cmd.v_mps, limits.v_max_mps), clamp(cmd.omega_radps, limits.omega_max_radps))


def limit_torques(tau: Torques, limits: Limits) -> Torques:
    """Scale both wheel torques by one factor so that neither exceeds τ_max.

    A common factor keeps the ratio τ_R/τ_L, so a saturated robot still turns the way it was
    asked instead of having one wheel clipped. Any non-finite torque zeroes both: one bad
    number means the computation behind both is suspect.
    """
    if not (math.isfinite(tau.right_nm) and math.isfinite(tau.left_nm)):
        return Torques(0.0, 0.0)
    peak = max(abs(tau.right_nm), abs(tau.left_nm))
    if peak <= limits.torque_max_nm:
        return tau
    k = limits.torque_max_nm / peak
    return Torques(tau.right_nm * k, tau.left_nm * k)
