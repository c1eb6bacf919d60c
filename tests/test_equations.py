"""The paper's equations against values worked by hand or built independently of the code."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wmrtrack.control.laws import (
    acceleration_law,
    computed_torque,
    error_rates,
    forward_dynamics,
    kinematic_law,
    kinematic_law_rate,
    lyapunov_kinematic,
    pose_from_tracking_point,
    tracking_errors,
    tracking_point,
    twist_from_wheel_speeds,
    wheel_speeds_from_twist,
)
from wmrtrack.control.model import (
    ReducedDynamics,
    RobotParams,
    coriolis_matrix,
    inertia_matrix,
    input_matrix,
)
from wmrtrack.control.types import Gains, Pose, ReferenceState, Twist, WheelSpeeds, wrap_angle

P = RobotParams()
G = Gains()


def test_table1_derived_mass_and_inertia() -> None:
    # m = 10 + 2·1 = 12 kg;  I = 10·0.08² + 2·1·0.105² + 0.2081 + 2·4.96e-4
    #   = 0.064 + 0.02205 + 0.2081 + 0.000992 = 0.295142 kg m²
    assert P.mass_kg == pytest.approx(12.0)
    assert P.inertia_kgm2 == pytest.approx(0.295142, abs=1e-9)


def test_point_p_eq15() -> None:
    assert tracking_point(Pose(1.0, 2.0, math.pi / 2), 0.08) == pytest.approx((1.0, 2.08))
    x, y = tracking_point(Pose(0.0, 0.0, math.radians(30)), 0.1)
    assert (x, y) == pytest.approx((0.1 * math.sqrt(3) / 2, 0.05))
    back = pose_from_tracking_point(x, y, math.radians(30), 0.1)
    assert (back.x_m, back.y_m) == pytest.approx((0.0, 0.0), abs=1e-15)


def _ref(x: float, y: float, h: float, v: float = 0.1, w: float = 0.0) -> ReferenceState:
    return ReferenceState(x, y, h, v, w)


def test_tracking_errors_eq19_by_hand() -> None:
    # heading 0, d = 0: the errors are the world offsets
    e = tracking_errors(Pose(0.0, 0.0, 0.0), _ref(1.0, 2.0, math.pi / 2), 0.0)
    assert (e.e1_m, e.e2_m, e.e3_rad) == pytest.approx((1.0, 2.0, math.pi / 2))
    # heading 90°: e1 = 0·1 + 1·2 = 2, e2 = −1·1 + 0·2 = −1, e3 = 0 − π/2
    e = tracking_errors(Pose(0.0, 0.0, math.pi / 2), _ref(1.0, 2.0, 0.0), 0.0)
    assert (e.e1_m, e.e2_m, e.e3_rad) == pytest.approx((2.0, -1.0, -math.pi / 2))
    # with d = 0.08 at heading 0, P sits at x = 0.08, so e1 shrinks by d
    e = tracking_errors(Pose(0.0, 0.0, 0.0), _ref(1.0, 0.0, 0.0), 0.08)
    assert e.e1_m == pytest.approx(0.92)
    # Table 1 start: P (0.27, 0.39) at 5°, R (0.28, 0.40) at 0°
    c, s = math.cos(math.radians(5)), math.sin(math.radians(5))
    start = pose_from_tracking_point(0.27, 0.39, math.radians(5), 0.08)
    e = tracking_errors(start, _ref(0.28, 0.40, 0.0), 0.08)
    assert e.e1_m == pytest.approx(0.01 * c + 0.01 * s)
    assert e.e2_m == pytest.approx(-0.01 * s + 0.01 * c)
    assert math.degrees(e.e3_rad) == pytest.approx(-5.0)


def test_heading_error_is_wrapped() -> None:
    e = tracking_errors(Pose(0.0, 0.0, -3.0), _ref(0.0, 0.0, 3.0), 0.0)
    assert e.e3_rad == pytest.approx(6.0 - 2 * math.pi)
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(7 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_kinematic_law_eq23_by_hand() -> None:
    e = tracking_errors(Pose(0.0, 0.0, 0.0), _ref(0.01, 0.002, math.radians(10), 0.1, 0.2), 0.0)
    cmd = kinematic_law(e, _ref(0.01, 0.002, math.radians(10), 0.1, 0.2), G, 0.08)
    # v_p = 0.1 cos 10° + 0.5·0.01 = 0.098481 + 0.005
    assert cmd.v_mps == pytest.approx(0.1 * math.cos(math.radians(10)) + 0.005)
    # ω_p = 0.2 + 1000·0.1·0.002 + 0.05 sin 10° = 0.2 + 0.2 + 0.0086824
    assert cmd.omega_radps == pytest.approx(0.4 + 0.05 * math.sin(math.radians(10)))


def test_lyapunov_eq21() -> None:
    e = tracking_errors(Pose(0.0, 0.0, 0.0), _ref(0.3, 0.4, math.pi / 3), 0.0)
    assert lyapunov_kinematic(e, G) == pytest.approx(0.5 * 0.09 + 0.5 * 0.16 + 0.5 / 1000)


def test_acceleration_law_eq25() -> None:
    u = acceleration_law(Twist(0.1, 0.2), Twist(0.01, -0.02), Twist(0.08, 0.25), G)
    assert u.v_mps == pytest.approx(0.01 + 50 * 0.02)
    assert u.omega_radps == pytest.approx(-0.02 + 50 * (-0.05))


def _matrices_by_hand(p: RobotParams, w: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M̄, V̄, B̄ from the physics, written out here without the project's model module."""
    r, b = 0.025, 0.105
    mass = 10.0 + 2 * 1.0
    inertia = 10.0 * 0.08**2 + 2 * 1.0 * b**2 + 0.2081 + 2 * 4.96e-4
    m_bar = np.diag([mass + 2 * 3.75e-4 / r**2, inertia + 2 * b**2 * 3.75e-4 / r**2])
    v_bar = np.array([[0.0, -10.0 * 0.08 * w], [10.0 * 0.08 * w, 0.0]])
    b_bar = np.array([[1 / r, 1 / r], [b / r, -b / r]])
    return m_bar, v_bar, b_bar


def test_model_matrices_of_eq9_match_the_physics() -> None:
    m_bar, v_bar, b_bar = _matrices_by_hand(P, 0.7)
    assert inertia_matrix(P) == pytest.approx(m_bar)
    assert coriolis_matrix(P, 0.7) == pytest.approx(v_bar)
    assert input_matrix(P) == pytest.approx(b_bar)


@given(st.floats(-2, 2), st.floats(-5, 5), st.floats(-0.5, 0.5), st.floats(-3, 3))
def test_eq12_equals_inverse_b_times_m_u_plus_v_v(u1: float, u2: float, v: float, w: float) -> None:
    m_bar, v_bar, b_bar = _matrices_by_hand(P, w)
    expected = np.linalg.solve(b_bar, m_bar @ [u1, u2] + v_bar @ [v, w])
    tau = computed_torque(Twist(u1, u2), Twist(v, w), P)
    assert [tau.right_nm, tau.left_nm] == pytest.approx(list(expected), abs=1e-9)


def test_eq12_pure_acceleration_by_hand() -> None:
    # u = (1 m/s², 0), at rest: τ_R = τ_L = (r m / 2 + I_w / r) = 0.15 + 0.015 = 0.165 N·m
    tau = computed_torque(Twist(1.0, 0.0), Twist(0.0, 0.0), P)
    assert tau.right_nm == pytest.approx(0.165)
    assert tau.left_nm == pytest.approx(0.165)


@given(st.floats(-2, 2), st.floats(-5, 5), st.floats(-0.5, 0.5), st.floats(-3, 3))
def test_forward_dynamics_inverts_computed_torque(u1: float, u2: float, v: float, w: float) -> None:
    tau = computed_torque(Twist(u1, u2), Twist(v, w), P)
    acc = forward_dynamics(tau.right_nm, tau.left_nm, v, w, ReducedDynamics.from_params(P))
    assert acc == pytest.approx((u1, u2), abs=1e-9)


def test_wheel_speeds_eq18_by_hand() -> None:
    w = wheel_speeds_from_twist(Twist(0.1, 0.0), P)
    assert (w.right_radps, w.left_radps) == pytest.approx((4.0, 4.0))
    w = wheel_speeds_from_twist(Twist(0.0, 1.0), P)
    assert (w.right_radps, w.left_radps) == pytest.approx((4.2, -4.2))
    t = twist_from_wheel_speeds(WheelSpeeds(5.0, 3.0), P)
    assert (t.v_mps, t.omega_radps) == pytest.approx((0.1, 0.025 / 0.21 * 2.0))


def _advance(pose: Pose, tw: Twist, dt: float) -> Pose:
    """Exact motion on a circular arc at constant (v, ω)."""
    if abs(tw.omega_radps) < 1e-12:
        return Pose(
            pose.x_m + tw.v_mps * dt * math.cos(pose.heading_rad),
            pose.y_m + tw.v_mps * dt * math.sin(pose.heading_rad),
            pose.heading_rad,
        )
    h1 = pose.heading_rad + tw.omega_radps * dt
    r = tw.v_mps / tw.omega_radps
    return Pose(
        pose.x_m + r * (math.sin(h1) - math.sin(pose.heading_rad)),
        pose.y_m - r * (math.cos(h1) - math.cos(pose.heading_rad)),
        h1,
    )


def _ref_advance(ref: ReferenceState, dt: float) -> ReferenceState:
    p = _advance(Pose(ref.x_m, ref.y_m, ref.heading_rad), Twist(ref.speed_mps, ref.omega_radps), dt)
    return ReferenceState(p.x_m, p.y_m, p.heading_rad, ref.speed_mps, ref.omega_radps)


def test_error_rates_match_numeric_derivative_and_eq20_misses_the_offset() -> None:
    pose, tw = Pose(0.1, -0.05, 0.3), Twist(0.09, 0.4)
    ref = _ref(0.2, 0.0, 0.5, 0.1, 0.37)
    d, h = 0.08, 1e-6
    e0 = tracking_errors(pose, ref, d)
    e1 = tracking_errors(_advance(pose, tw, h), _ref_advance(ref, h), d)
    numeric = ((e1.e1_m - e0.e1_m) / h, (e1.e2_m - e0.e2_m) / h, (e1.e3_rad - e0.e3_rad) / h)
    assert error_rates(e0, tw, ref, d) == pytest.approx(numeric, rel=1e-4, abs=1e-7)
    printed = error_rates(e0, tw, ref, 0.0)  # eq. 20 as printed
    assert numeric[1] - printed[1] == pytest.approx(-d * tw.omega_radps, rel=1e-3)


def test_command_rate_matches_numeric_derivative_of_eq23() -> None:
    pose, tw = Pose(0.1, -0.05, 0.3), Twist(0.09, 0.4)
    ref = _ref(0.2, 0.0, 0.5, 0.1, 0.37)
    d, h = 0.08, 1e-6
    c0 = kinematic_law(tracking_errors(pose, ref, d), ref, G, d)
    ref1 = _ref_advance(ref, h)
    c1 = kinematic_law(tracking_errors(_advance(pose, tw, h), ref1, d), ref1, G, d)
    rate = kinematic_law_rate(tracking_errors(pose, ref, d), tw, ref, G, d)
    assert rate.v_mps == pytest.approx((c1.v_mps - c0.v_mps) / h, rel=1e-3)
    assert rate.omega_radps == pytest.approx((c1.omega_radps - c0.omega_radps) / h, rel=1e-3)
