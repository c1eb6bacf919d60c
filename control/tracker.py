"""The two control layers as pure functions: the outer kinematic law at camera rate and the
inner acceleration/computed-torque law at telemetry rate (DESIGN.md, "Data flow").

Running eq. 25 with k₄ = 50 s⁻¹ only at 30 Hz would overshoot the velocity loop (k₄·T ≈ 1.7),
so the inner law runs on every wheel-speed sample with the latest outer command held.
"""

from __future__ import annotations

from dataclasses import dataclass

from wmrtrack.control.laws import (
    acceleration_law,
    computed_torque,
    kinematic_law,
    kinematic_law_rate,
    tracking_errors,
)
from wmrtrack.control.model import RobotParams
from wmrtrack.control.saturation import clamp, limit_torques, limit_twist
from wmrtrack.control.types import (
    Gains,
    Limits,
    Pose,
    ReferenceState,
    Torques,
    TrackingError,
    Twist,
)


@dataclass(frozen=True)
class OuterCommand:
    """Result of one outer-loop step: the errors, v_p (limited) and its rate v̇_p; for a
    peer law that follows the path on its own, how far along it the robot is."""

    errors: TrackingError
    command: Twist
    command_rate: Twist
    progress_m: float = 0.0


STOP_COMMAND = OuterCommand(TrackingError(0.0, 0.0, 0.0), Twist(0.0, 0.0), Twist(0.0, 0.0))


def outer_step(
    pose: Pose,
    ref: ReferenceState,
    twist: Twist,
    gains: Gains,
    limits: Limits,
    params: RobotParams,
) -> OuterCommand:
    """Errors (eq. 19) → v_p (eq. 23, limited) and its analytic rate v̇_p.

    Where a component of v_p is saturated its rate is zeroed: the command is not changing
    there, and feeding the unsaturated slope forward would push the robot past the limit.
    """
    e = tracking_errors(pose, ref, params.point_offset_m)
    raw = kinematic_law(e, ref, gains, params.point_offset_m)
    cmd = limit_twist(raw, limits)
    rate = kinematic_law_rate(e, twist, ref, gains, params.point_offset_m)
    v_rate = rate.v_mps if cmd.v_mps == raw.v_mps else 0.0
    w_rate = rate.omega_radps if cmd.omega_radps == raw.omega_radps else 0.0
    big = 100.0  # [m/s², rad/s²] a rate beyond this is a glitch, not a plan
    return OuterCommand(e, cmd, Twist(clamp(v_rate, big), clamp(w_rate, big)))


def limited(
    errors: TrackingError, raw: Twist, rate: Twist, limits: Limits, progress_m: float = 0.0
) -> OuterCommand:
    """v_p limited (eq. 6); where a component is saturated its rate is zeroed (see
    :func:`outer_step`)."""
    cmd = limit_twist(raw, limits)
    v_rate = rate.v_mps if cmd.v_mps == raw.v_mps else 0.0
    w_rate = rate.omega_radps if cmd.omega_radps == raw.omega_radps else 0.0
    big = 100.0  # [m/s², rad/s²] a rate beyond this is a glitch, not a plan
    return OuterCommand(errors, cmd, Twist(clamp(v_rate, big), clamp(w_rate, big)), progress_m)


def inner_step(
    outer: OuterCommand, twist: Twist, gains: Gains, limits: Limits, params: RobotParams
) -> tuple[Twist, Torques]:
    """u = v̇_p + k₄(v_p − v) (eq. 25) → τ (eq. 12) → per-wheel limit and finite guard."""
    u = acceleration_law(outer.command, outer.command_rate, twist, gains)
    return u, limit_torques(computed_torque(u, twist, params), limits)
