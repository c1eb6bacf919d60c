"""The paper's equations, one function each (Lam & Dat; numbers in the docstrings).

Eq. 20 as printed omits the point-P offset: differentiating eq. 19 with P = P_o + d·(cos φ,
sin φ) gives ė₂ = −ω e₁ + v_r sin e₃ − d ω, not −ω e₁ + v_r sin e₃. The controller keeps eq. 23
exactly as published (so the paper's Lyapunov argument, eq. 21–22, does not strictly hold);
the extra term adds −d ω e₂ to V̇_o, of which −d k₂ v_r e₂² is damping and the rest is
bounded by the small heading error. It converges: the closed-loop tests measure V_o and the
settled errors. The analytic v̇_p below uses the true derivative (with the d term), because
it must describe how v_p actually changes along the robot's motion.
"""

from __future__ import annotations

import math

from wmrtrack.control.model import ReducedDynamics, RobotParams, wheel_friction_nm
from wmrtrack.control.types import (
    Gains,
    Pose,
    ReferenceState,
    Torques,
    TrackingError,
    Twist,
    WheelSpeeds,
    wrap_angle,
)


def tracking_point(pose: Pose, d_m: float) -> tuple[float, float]:
    """Point P ahead of the axle midpoint, eq. 15: (x + d cos φ, y + d sin φ)."""
    return (
        pose.x_m + d_m * math.cos(pose.heading_rad),
        pose.y_m + d_m * math.sin(pose.heading_rad),
    )


def pose_from_tracking_point(x_p_m: float, y_p_m: float, heading_rad: float, d_m: float) -> Pose:
    """Inverse of eq. 15: the axle-midpoint pose whose point P is (x_p, y_p)."""
    return Pose(
        x_p_m - d_m * math.cos(heading_rad), y_p_m - d_m * math.sin(heading_rad), heading_rad
    )


def tracking_errors(pose: Pose, ref: ReferenceState, d_m: float) -> TrackingError:
    """Tracking errors of point P in the robot frame, eq. 19 (e₃ wrapped to (−π, π]).

    .. math:: e_1 = \\cos φ\\,(x_r - x_p) + \\sin φ\\,(y_r - y_p),\\quad
              e_2 = -\\sin φ\\,(x_r - x_p) + \\cos φ\\,(y_r - y_p),\\quad
              e_3 = φ_r - φ
    """
    xp, yp = tracking_point(pose, d_m)
    dx, dy = ref.x_m - xp, ref.y_m - yp
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    return TrackingError(
        c * dx + s * dy, -s * dx + c * dy, wrap_angle(ref.heading_rad - pose.heading_rad)
    )


def error_rates(
    e: TrackingError, twist: Twist, ref: ReferenceState, d_m: float = 0.0
) -> tuple[float, float, float]:
    """Error dynamics, eq. 20, with the point-P term the paper leaves out.

    With ``d_m = 0`` this is eq. 20 as printed; with the real offset it is the exact time
    derivative of eq. 19 along the robot's motion:

    .. math:: \\dot e_1 = -v + ω e_2 + v_r \\cos e_3,\\quad
              \\dot e_2 = -ω e_1 + v_r \\sin e_3 - d ω,\\quad
              \\dot e_3 = ω_r - ω
    """
    v, w = twist.v_mps, twist.omega_radps
    return (
        -v + w * e.e2_m + ref.speed_mps * math.cos(e.e3_rad),
        -w * e.e1_m + ref.speed_mps * math.sin(e.e3_rad) - d_m * w,
        ref.omega_radps - w,
    )


def lyapunov_kinematic(e: TrackingError, gains: Gains) -> float:
    """Lyapunov candidate of eq. 21: V_o = ½e₁² + ½e₂² + (1 − cos e₃)/k₂."""
    return 0.5 * e.e1_m**2 + 0.5 * e.e2_m**2 + (1.0 - math.cos(e.e3_rad)) / gains.k2


def _carries_lag(ref: ReferenceState) -> bool:
    # a reference on a line with no lag yet (or eq. 23 as published) has both at zero; where
    # the lag is in use they are never both zero on a curve, so the terms below stay continuous
    return ref.heading_lag_rad != 0.0 or ref.heading_lag_rate_radps != 0.0


def _along_track_m(e: TrackingError, lag_rad: float) -> float:
    """δ, how far P is behind R along the path, with the body e₃* behind the tangent."""
    return e.e1_m * math.cos(lag_rad) + e.e2_m * math.sin(lag_rad)


def kinematic_law(e: TrackingError, ref: ReferenceState, gains: Gains, d_m: float) -> Twist:
    """Backstepping velocity command, eq. 23, with the heading lag e₃* when the reference
    carries one (control/heading_lag.py; e₃* = 0 is eq. 23 as published, bit for bit).

    .. math:: v_p = v_r \\cos ε_3 + k_1 e_1,\\quad
              ω_p = (ω_r - \\dot e_3^*) + k_2 v_r (e_2 - e_1 t) + \\tfrac{k_1}{d} e_1 t
                    + k_3 \\sin(ε_3 - e_3^*),

    with t = tan e₃*, ε₃ = e₃ − κ δ and δ = e₁ cos e₃* + e₂ sin e₃* (with no lag, t = 0 and
    ε₃ = e₃: eq. 23). With the lag, P exactly on R and e₃ = e₃* give v_p = v_r cos e₃* and
    ω_p = v_r sin e₃*/d: the motion that keeps P on the path (the lag's derivation).

    The other terms (past the paper) keep an along-track error δ (P on the path, behind R)
    along the path; k₁ = 0.5 s⁻¹ leaves δ ≈ 7-10 mm when an arc begins at 0.3 m/s.
    - Eq. 19 is in the body frame, which is e₃* off the tangent: P behind R by δ has
      e₁ = δ cos e₃*, e₂ = δ sin e₃*. Eq. 23 would turn to close that e₂, pushing P off the
      path sideways by δ sin e₃* (1.8 mm on the paper's arc at 0.3 m/s). Here the lateral
      pull acts on e₂ − e₁ t, zero for that δ, and the along-track pull moves P along the
      tangent: P's velocity in the body frame is (v, dω) (eq. 15), and (k₁e₁, k₁e₁t) is
      k₁δ (cos e₃*, sin e₃*).
    - On an arc the tangent at P is κδ behind R's, so e₃ overstates the body's lag behind P's
      own tangent by κδ; ε₃ takes it out. Without it v_r cos e₃ slows P, δ grows through the
      turn (10 → 17 mm on the tight turn at 0.3 m/s) and P cuts the arc by up to 1.9 mm.
    """
    lag, e3 = ref.heading_lag_rad, e.e3_rad
    omega = ref.omega_radps - ref.heading_lag_rate_radps + gains.k2 * ref.speed_mps * e.e2_m
    if _carries_lag(ref):
        t = math.tan(lag)
        e3 -= ref.curvature_1pm * _along_track_m(e, lag)
        omega += (gains.k1 / d_m - gains.k2 * ref.speed_mps) * e.e1_m * t
    return Twist(
        # feed-forward of the reference speed projected on the heading; e₁ closes the gap along it
        ref.speed_mps * math.cos(e3) + gains.k1 * e.e1_m,
        # turn rate that keeps P on the path, plus a lateral pull that scales with speed, plus
        # alignment with the heading P needs (its tangent, less the lag)
        omega + gains.k3 * math.sin(e3 - lag),
    )


def kinematic_law_rate(
    e: TrackingError, twist: Twist, ref: ReferenceState, gains: Gains, d_m: float
) -> Twist:
    """Time derivative (v̇_p, ω̇_p) of eq. 23 (as :func:`kinematic_law` extends it) along the
    actual motion, for eq. 25.

    Analytic rather than a finite difference of camera-rate samples: the difference of two
    noisy poses 33 ms apart, times k₂ = 1000, would put the camera noise straight into the
    torque. Uses the exact error dynamics (:func:`error_rates` with the offset d) and the
    measured twist; v̇_r and ω̇_r come from the reference generator (zero at constant speed;
    the curvature step between a line and an arc is an impulse in ω̇_r and is not fed forward,
    nor is it in κδ), ė₃* and ë₃* from the heading lag when the reference carries one.
    """
    de1, de2, de3 = error_rates(e, twist, ref, d_m)
    vr, ar = ref.speed_mps, ref.accel_mps2
    lag, lag_rate = ref.heading_lag_rad, ref.heading_lag_rate_radps
    e3 = e.e3_rad
    w_dot = (ref.omega_dot_radps2 - ref.heading_lag_accel_radps2) + gains.k2 * (
        ar * e.e2_m + vr * de2
    )
    if _carries_lag(ref):
        t, c, s = math.tan(lag), math.cos(lag), math.sin(lag)
        kappa = ref.curvature_1pm
        e3 -= kappa * _along_track_m(e, lag)
        de3 -= kappa * (de1 * c + de2 * s + (e.e2_m * c - e.e1_m * s) * lag_rate)
        gain = gains.k1 / d_m - gains.k2 * vr
        w_dot += gain * (de1 * t + e.e1_m * lag_rate * (1.0 + t * t))
        w_dot -= gains.k2 * ar * e.e1_m * t
    # the heading term acts on ε₃ − e₃* (zero lag: eq. 23 as published, the same figures)
    w_dot += gains.k3 * math.cos(e3 - lag) * (de3 - lag_rate)
    v_dot = ar * math.cos(e3) - vr * math.sin(e3) * de3 + gains.k1 * de1
    return Twist(v_dot, w_dot)


def acceleration_law(command: Twist, command_rate: Twist, twist: Twist, gains: Gains) -> Twist:
    """Auxiliary acceleration input, eq. 25: u = v̇_p + K₄ (v_p − v), K₄ = k₄ I.

    Returned as a Twist whose fields are accelerations [m/s², rad/s²].
    """
    return Twist(
        command_rate.v_mps + gains.k4 * (command.v_mps - twist.v_mps),
        command_rate.omega_radps + gains.k4 * (command.omega_radps - twist.omega_radps),
    )


def computed_torque(u: Twist, twist: Twist, p: RobotParams) -> Torques:
    """Computed-torque law, eq. 11–12: τ = B̄⁻¹ [M̄ u + V̄ v + F̄].

    Written out (eq. 12), with m = m_c + 2m_w and I = m_c d² + 2m_w b² + I_c + 2I_m:

    .. math:: τ_R = (\\tfrac{r}{2}m + \\tfrac{I_w}{r}) u_1
                    + (\\tfrac{r}{2b}I + \\tfrac{b}{r}I_w) u_2
                    + \\tfrac{r}{2b} m_c d ω (v - b ω) + τ_{f,R}

              τ_L = (\\tfrac{r}{2}m + \\tfrac{I_w}{r}) u_1
                    - (\\tfrac{r}{2b}I + \\tfrac{b}{r}I_w) u_2
                    + \\tfrac{r}{2b} m_c d ω (-v - b ω) + τ_{f,L}

    Each wheel's line holds with its own radius (r_R in τ_R, r_L in τ_L): wheel i must push
    the body with its share of the force and moment, times r_i, and spin up its own
    inertia, I_w (u_1 ± b u_2)/r_i. F̄ is the wheel friction (:func:`wheel_friction_nm`) at
    the wheel speeds of the measured twist (eq. 18), zero in Table 1 and then not added.
    """
    b, iw = p.half_axle_m, p.wheel_inertia_axle_kgm2
    v, w = twist.v_mps, twist.omega_radps

    def wheel(r: float) -> tuple[float, float, float]:
        a_lin = 0.5 * r * p.mass_kg + iw / r
        a_rot = 0.5 * r / b * p.inertia_kgm2 + b / r * iw
        return a_lin, a_rot, 0.5 * r / b * p.body_mass_kg * p.com_offset_m * w

    lin_r, rot_r, c_r = wheel(p.radius_right_m)
    lin_l, rot_l, c_l = wheel(p.radius_left_m)
    tau_r = lin_r * u.v_mps + rot_r * u.omega_radps + c_r * (v - b * w)
    tau_l = lin_l * u.v_mps - rot_l * u.omega_radps + c_l * (-v - b * w)
    if p.has_friction:
        ws = wheel_speeds_from_twist(twist, p)
        tau_r += wheel_friction_nm(ws.right_radps, p.viscous_right_nmsprad, p.coulomb_right_nm)
        tau_l += wheel_friction_nm(ws.left_radps, p.viscous_left_nmsprad, p.coulomb_left_nm)
    return Torques(tau_r, tau_l)


def forward_dynamics(
    tau_r_nm: float,
    tau_l_nm: float,
    v_mps: float,
    omega_radps: float,
    dyn: ReducedDynamics,
    force_n: float = 0.0,
    moment_nm: float = 0.0,
) -> tuple[float, float]:
    """Accelerations (v̇, ω̇) from eq. 9: M̄ v̇ = B̄ τ − V̄ v − F̄ − τ̄_d.

    ``force_n`` and ``moment_nm`` are the sum of friction F̄ and disturbance τ̄_d (generalised
    force [N], yaw moment [N·m]) outside the model; the model's own wheel friction is added
    here. Scalars in and out: the plant calls this four times per millisecond of simulated
    time.
    """
    c = dyn.coriolis * omega_radps
    p = dyn.params
    if p is None:
        # equal radii, no wheel friction: eq. 9 as printed, M̄ diagonal
        force = (tau_r_nm + tau_l_nm) / dyn.wheel_radius_m
        moment = dyn.half_axle_m * (tau_r_nm - tau_l_nm) / dyn.wheel_radius_m
        return (
            (force + c * omega_radps - force_n) / dyn.mass_v,
            (moment - c * v_mps - moment_nm) / dyn.inertia_w,
        )
    rr, rl, b = p.radius_right_m, p.radius_left_m, p.half_axle_m
    wr, wl = (v_mps + b * omega_radps) / rr, (v_mps - b * omega_radps) / rl  # eq. 18
    # the friction torque at each wheel takes away from that wheel's drive torque
    tr = tau_r_nm - wheel_friction_nm(wr, p.viscous_right_nmsprad, p.coulomb_right_nm)
    tl = tau_l_nm - wheel_friction_nm(wl, p.viscous_left_nmsprad, p.coulomb_left_nm)
    f = tr / rr + tl / rl + c * omega_radps - force_n
    m = b * (tr / rr - tl / rl) - c * v_mps - moment_nm
    # M̄ = [[mass_v, k], [k, inertia_w]] solved by Cramer's rule
    k = dyn.coupling
    det = dyn.mass_v * dyn.inertia_w - k * k
    return (dyn.inertia_w * f - k * m) / det, (dyn.mass_v * m - k * f) / det


def wheel_speeds_from_twist(twist: Twist, p: RobotParams) -> WheelSpeeds:
    """Wheel speeds from body velocities, eq. 18: ω_R = (v + bω)/r_R, ω_L = (v − bω)/r_L."""
    b = p.half_axle_m
    return WheelSpeeds(
        (twist.v_mps + b * twist.omega_radps) / p.radius_right_m,
        (twist.v_mps - b * twist.omega_radps) / p.radius_left_m,
    )


def twist_from_wheel_speeds(w: WheelSpeeds, p: RobotParams) -> Twist:
    """Inverse of eq. 18: v = (r_R ω_R + r_L ω_L)/2, ω = (r_R ω_R − r_L ω_L)/(2b)."""
    b = p.half_axle_m
    if p.equal_radii:
        # as printed, one r: the same figures, bit for bit, as before per-wheel radii
        r = p.wheel_radius_m
        return Twist(
            0.5 * r * (w.right_radps + w.left_radps), 0.5 * r / b * (w.right_radps - w.left_radps)
        )
    sr, sl = p.radius_right_m * w.right_radps, p.radius_left_m * w.left_radps
    return Twist(0.5 * (sr + sl), 0.5 / b * (sr - sl))
