"""Peer tracking laws behind one interface, for comparison with the paper's (eq. 23).

Every law here is an *outer* law: from the pose (carried to the present by the loop), the
moving reference R and the measured twist it returns the velocity command (v_p, ω_p) and
its rate; the same computed-torque inner loop (eq. 25, 11–12), the same limits, vision and
latency compensation turn it into wheel torques (control/tracker.py). Pure functions: the
only memory a law needs between ticks (how far along the path the robot is) is passed in
and returned (``progress_m``).

- ``kanayama``: Y. Kanayama, Y. Kimura, F. Miyazaki, T. Noguchi, "A stable tracking control
  method for an autonomous mobile robot", IEEE ICRA 1990, eq. (7): the axle midpoint tracks
  the reference posture (R, heading of the path at R).
- ``rpp``: regulated pure pursuit, S. Macenski, S. Singh, F. Martín, J. Ginés, "Regulated
  pure pursuit for robot path tracking", Autonomous Robots 47 (2023), as in ROS 2 Nav2's
  ``nav2_regulated_pure_pursuit_controller``: a lookahead point on the path ahead of the
  axle's closest point, curvature 2 y_L / L², speed regulated down on tight curvature and
  near the end. It follows the path, not the moving R.
- ``stanley``: G. M. Hoffmann, C. J. Tomlin, M. Montemerlo, S. Thrun, "Autonomous automobile
  trajectory tracking for off-road driving", ACC 2007 (the Stanley law), with the front axle
  replaced by P: steer P's velocity to the path heading plus atan(k e / v).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmrtrack.control.laws import error_rates, tracking_point
from wmrtrack.control.path import ReferencePath
from wmrtrack.control.types import Pose, ReferenceState, TrackingError, Twist, wrap_angle

# [m] the closest point is searched this far behind and ahead of the last one
SEARCH_BACK_M, SEARCH_AHEAD_M = 0.05, 0.3


@dataclass(frozen=True)
class KanayamaGains:
    kx: float = 1.0  # [1/s]   along-track gain
    ky: float = 400.0  # [1/m²]  cross-track gain
    ktheta: float = 20.0  # [1/m] heading gain


@dataclass(frozen=True)
class RppGains:
    lookahead_m: float = 0.12  # [m] L
    min_radius_m: float = 0.3  # [m] below this radius of curvature the speed is scaled down
    approach_m: float = 0.05  # [m] distance to the end below which the speed is scaled down
    min_speed_mps: float = 0.01  # [m/s] floor of the regulated speed before the end


@dataclass(frozen=True)
class StanleyGains:
    k: float = 2.0  # [1/s] cross-track gain (atan(k e / v))
    k_soft_mps: float = 0.01  # [m/s] softening of the speed in atan(k e / (v + k_soft))
    k_heading: float = 1.0  # [-] heading term weight


@dataclass(frozen=True)
class PeerCommand:
    errors: TrackingError  # the errors the law acts on (for the log)
    command: Twist
    command_rate: Twist
    progress_m: float  # arc length of the robot's closest path point (for the next tick)


def axle_reference_errors(pose: Pose, ref: ReferenceState) -> TrackingError:
    """Kanayama's error posture (his eq. 3): R and the path heading in the axle's frame."""
    dx, dy = ref.x_m - pose.x_m, ref.y_m - pose.y_m
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    return TrackingError(
        c * dx + s * dy, -s * dx + c * dy, wrap_angle(ref.heading_rad - pose.heading_rad)
    )


def kanayama_law(
    pose: Pose, ref: ReferenceState, twist: Twist, g: KanayamaGains
) -> tuple[TrackingError, Twist, Twist]:
    """Kanayama et al. 1990, eq. 7, and its time derivative along the motion.

    .. math:: v = v_r \\cos e_θ + K_x e_x,\\quad
              ω = ω_r + v_r (K_y e_y + K_θ \\sin e_θ)
    """
    e = axle_reference_errors(pose, ref)
    vr, wr = ref.speed_mps, ref.omega_radps
    s3, c3 = math.sin(e.e3_rad), math.cos(e.e3_rad)
    cmd = Twist(vr * c3 + g.kx * e.e1_m, wr + vr * (g.ky * e.e2_m + g.ktheta * s3))
    de1, de2, de3 = error_rates(e, twist, ref, 0.0)  # eq. 20 holds exactly at the axle
    rate = Twist(
        ref.accel_mps2 * c3 - vr * s3 * de3 + g.kx * de1,
        ref.omega_dot_radps2
        + ref.accel_mps2 * (g.ky * e.e2_m + g.ktheta * s3)
        + vr * (g.ky * de2 + g.ktheta * c3 * de3),
    )
    return e, cmd, rate


def _signed_offset(path: ReferencePath, s_m: float, x_m: float, y_m: float) -> tuple[float, float]:
    """(cross-track e, left of the path positive [m], path heading [rad]) at arc length s."""
    p = path.at(s_m)
    e = -math.sin(p.heading_rad) * (x_m - p.x_m) + math.cos(p.heading_rad) * (y_m - p.y_m)
    return e, p.heading_rad


def _end_speed(path: ReferencePath, s_m: float, speed_mps: float, decel_mps2: float) -> float:
    """v_r, braked at ``decel`` to stop at the path end (as R brakes, control/reference.py)."""
    left = max(path.length_m - s_m, 0.0)
    return min(speed_mps, math.sqrt(2.0 * decel_mps2 * left))


def rpp_law(
    pose: Pose,
    path: ReferencePath,
    speed_mps: float,
    decel_mps2: float,
    progress_m: float,
    g: RppGains,
) -> PeerCommand:
    """Regulated pure pursuit (Macenski et al. 2023; Nav2) for the axle midpoint.

    .. math:: κ = 2 y_L / L^2,\\quad v = v_r \\min(1, R_κ / R_{min}),\\quad ω = v κ

    with (x_L, y_L) the lookahead point in the robot frame, R_κ = 1/|κ|; near the end the
    speed follows R's braking and then the distance left (approach scaling).
    """
    s = path.closest_s(pose.x_m, pose.y_m, progress_m - SEARCH_BACK_M, progress_m + SEARCH_AHEAD_M)
    look = path.at(min(s + g.lookahead_m, path.length_m))
    dx, dy = look.x_m - pose.x_m, look.y_m - pose.y_m
    c, sn = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    xl, yl = c * dx + sn * dy, -sn * dx + c * dy
    l2 = max(xl * xl + yl * yl, 1e-6)
    kappa = 2.0 * yl / l2
    v = speed_mps
    if abs(kappa) * g.min_radius_m > 1.0:  # curvature regulation
        v *= 1.0 / (abs(kappa) * g.min_radius_m)
    v = min(v, _end_speed(path, s, speed_mps, decel_mps2))
    left = path.length_m - s
    if left < g.approach_m:  # approach velocity scaling (Nav2), to a stop at the end
        v = min(v, max(speed_mps * left / g.approach_m, 0.0))
    elif v < g.min_speed_mps:
        v = g.min_speed_mps
    e_lat, heading = _signed_offset(path, s, pose.x_m, pose.y_m)
    errors = TrackingError(0.0, -e_lat, wrap_angle(heading - pose.heading_rad))
    return PeerCommand(errors, Twist(v, v * kappa), Twist(0.0, 0.0), s)


def stanley_law(
    pose: Pose,
    path: ReferencePath,
    speed_mps: float,
    decel_mps2: float,
    progress_m: float,
    d_m: float,
    g: StanleyGains,
) -> PeerCommand:
    """Stanley (Hoffmann et al. 2007) with P, a distance d ahead of the axle, as front axle.

    .. math:: δ = k_h (θ_p - φ) + \\arctan\\frac{k\\, e}{v + k_s},\\quad
              ω = v \\tan(δ) / d

    δ is the direction of P's velocity relative to the heading (P moves along
    (v, d ω) in the body frame, so tan δ = d ω / v); e is P's cross-track error (right of
    the path positive, so that δ > 0 turns it back), θ_p the path heading at P's closest point.
    """
    xp, yp = tracking_point(pose, d_m)
    s = path.closest_s(xp, yp, progress_m - SEARCH_BACK_M, progress_m + SEARCH_AHEAD_M)
    e_left, heading = _signed_offset(path, s, xp, yp)
    v = _end_speed(path, s, speed_mps, decel_mps2)
    e3 = wrap_angle(heading - pose.heading_rad)
    delta = g.k_heading * e3 + math.atan2(-g.k * e_left, v + g.k_soft_mps)
    delta = max(-1.4, min(1.4, delta))  # [rad] short of ±90°, where tan δ has no limit
    errors = TrackingError(0.0, -e_left, e3)
    return PeerCommand(errors, Twist(v, v * math.tan(delta) / d_m), Twist(0.0, 0.0), s)
