"""Dead reckoning: a camera pose carried forward in time by the wheels (delay compensation).

A camera pose is 60–150 ms old when it reaches the loop (DESIGN.md, "Time and latency"); the
wheel speeds arrive every 5 ms. Between the pose's capture time and now the robot moved
along eq. 6 with the twist the wheels report (eq. 18 inverted); integrating that motion
gives the pose *now*, which is what the kinematic law must act on.

Pure: the samples and times are passed in; the buffer that collects them lives in the loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from wmrtrack.control.types import Pose, Twist, wrap_angle

_SMALL_TURN_RAD = 1e-6  # below this ω·dt the chord formula loses digits; use the series


@dataclass(frozen=True)
class TwistSample:
    """The robot's twist from one wheel-speed report, held from ``t_s`` to the next one.

    ``reported`` is False for a twist known without a report (a robot standing still
    before it was armed): its hold is not a gap in the record.
    """

    t_s: float
    twist: Twist
    reported: bool = True


class OdometryError(ValueError):
    """The wheel record cannot carry a pose over the asked interval (no silent wrong pose)."""


def integrate_twist(pose: Pose, twist: Twist, dt_s: float) -> Pose:
    """Eq. 6 integrated exactly over ``dt_s`` at constant (v, ω): a circular arc.

    .. math:: x' = x + \\frac{v}{\\omega}(\\sin(\\phi + \\omega t) - \\sin\\phi),\\quad
              y' = y - \\frac{v}{\\omega}(\\cos(\\phi + \\omega t) - \\cos\\phi),\\quad
              \\phi' = \\phi + \\omega t

    and the straight line ``x' = x + v t cos φ`` … in the limit ω → 0.
    """
    v, w = twist.v_mps, twist.omega_radps
    turn = w * dt_s
    phi = pose.heading_rad
    if abs(turn) < _SMALL_TURN_RAD:
        # chord of a nearly straight arc: along the mean heading (second order in ω·dt)
        mid = phi + 0.5 * turn
        dx, dy = v * dt_s * math.cos(mid), v * dt_s * math.sin(mid)
    else:
        radius = v / w
        dx = radius * (math.sin(phi + turn) - math.sin(phi))
        dy = -radius * (math.cos(phi + turn) - math.cos(phi))
    return Pose(pose.x_m + dx, pose.y_m + dy, wrap_angle(phi + turn))


def propagate(
    pose: Pose,
    t_from_s: float,
    t_to_s: float,
    samples: Sequence[TwistSample],
    max_gap_s: float,
) -> Pose:
    """``pose`` at ``t_from_s`` carried to ``t_to_s`` through ``samples`` (zero-order hold).

    ``samples`` are ordered by time; each holds from its time until the next sample's (the
    last one until ``t_to_s``). The interval must be covered: a sample at or before
    ``t_from_s``, no two consecutive samples (nor the last one and ``t_to_s``) further apart
    than ``max_gap_s``.

    Raises
    ------
    OdometryError
        ``t_to_s`` before ``t_from_s``, samples out of order, the interval starting before
        the first sample, or a gap in the record longer than ``max_gap_s``.
    """
    if t_to_s < t_from_s:
        raise OdometryError(f"cannot propagate backwards in time ({t_from_s} → {t_to_s} s)")
    if t_to_s == t_from_s:
        return pose
    if not samples or samples[0].t_s > t_from_s:
        first = samples[0].t_s if samples else None
        raise OdometryError(
            f"no wheel record at the pose's time {t_from_s:.4f} s (record starts at {first})"
        )
    # the last sample at or before t_from_s, then every one up to t_to_s
    start = 0
    for i, s in enumerate(samples):
        if i and s.t_s < samples[i - 1].t_s:
            raise OdometryError("wheel record out of time order")
        if s.t_s <= t_from_s:
            start = i
    t = t_from_s
    out = pose
    for i in range(start, len(samples)):
        s = samples[i]
        t_next = samples[i + 1].t_s if i + 1 < len(samples) else t_to_s
        t_end = min(t_next, t_to_s)
        if s.reported and t_end - s.t_s > max_gap_s:
            raise OdometryError(
                f"gap of {(t_end - s.t_s) * 1e3:.0f} ms in the wheel record at {s.t_s:.4f} s "
                f"(limit {max_gap_s * 1e3:.0f} ms)"
            )
        if t_end > t:
            out = integrate_twist(out, s.twist, t_end - t)
            t = t_end
        if t >= t_to_s:
            break
    return out
