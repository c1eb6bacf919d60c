"""The heading lag e₃*(s) (control/heading_lag.py): its equation against geometry worked by
hand, and the law fed with it against eq. 23 as published, closed loop in sim."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.app.config import load_config
from wmrtrack.app.runlog import records_to_columns
from wmrtrack.app.sim.loop import run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary
from wmrtrack.control.heading_lag import heading_lag_at, heading_lag_profile, with_heading_lag
from wmrtrack.control.laws import (
    kinematic_law,
    kinematic_law_rate,
    pose_from_tracking_point,
    tracking_errors,
)
from wmrtrack.control.path import Arc, Line, ReferencePath
from wmrtrack.control.reference import SpeedProfile, reference_at
from wmrtrack.control.types import Gains

D = 0.08  # [m] Table 1's d


def test_lag_settles_to_asin_d_over_r_on_an_arc_and_back_to_zero() -> None:
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.3), Arc(0.27, math.pi), Line(0.5)])
    prof = heading_lag_profile(path, D)
    assert heading_lag_at(prof, 0.1) == (0.0, 0.0)  # a line from the start: no lag
    lag_arc, slope = heading_lag_at(prof, 0.3 + 0.27 * math.pi - 0.01)  # ≈ 10 relaxation lengths in
    assert lag_arc == pytest.approx(math.asin(D / 0.27), abs=1e-4)
    assert abs(slope) < 1e-3
    # just past the joint it starts at 0 and grows at κ: continuous, the turn needs no step
    lag_in, slope_in = heading_lag_at(prof, 0.3 + 1e-3)
    assert 0.0 < lag_in < 1.1e-3 / 0.27
    assert slope_in == pytest.approx(1 / 0.27, rel=0.02)
    lag_out, _ = heading_lag_at(prof, path.length_m)
    assert abs(lag_out) < 1e-3  # 0.5 m of line: 6 relaxations of d


def test_lag_matches_the_closed_form_on_an_arc_entered_from_a_line() -> None:
    # tan(e/2) = t solves de/ds = κ − sin(e)/d in closed form (κd < 1): with a = κ, b = 1/d,
    # dt/ds = (a/2)(1 + t²) − b t, roots t± = (b ± √(b² − a²))/a; t(0) = 0
    r = 0.35
    a, b = 1.0 / r, 1.0 / D
    tp, tm = (b + math.sqrt(b * b - a * a)) / a, (b - math.sqrt(b * b - a * a)) / a
    lam = 0.5 * a * (tp - tm)
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.2), Arc(r, 1.0)])
    prof = heading_lag_profile(path, D)
    for u in (0.01, 0.05, 0.1, 0.2):
        k = math.exp(-lam * u)
        t = tm * tp * (1 - k) / (tp - tm * k)
        assert heading_lag_at(prof, 0.2 + u)[0] == pytest.approx(2 * math.atan(t), abs=1e-6)


def test_robot_in_the_lagged_pose_is_commanded_the_motion_that_keeps_p_on_the_path() -> None:
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.2), Arc(0.3, 2.0)])
    prof = heading_lag_profile(path, D)
    ref = with_heading_lag(reference_at(path, SpeedProfile(0.1), 3.0), prof)
    assert ref.heading_lag_rad > 0.05
    pose = pose_from_tracking_point(ref.x_m, ref.y_m, ref.heading_rad - ref.heading_lag_rad, D)
    e = tracking_errors(pose, ref, D)
    assert (e.e1_m, e.e2_m) == pytest.approx((0.0, 0.0), abs=1e-12)
    cmd = kinematic_law(e, ref, Gains(), D)
    lag = ref.heading_lag_rad
    assert cmd.v_mps == pytest.approx(0.1 * math.cos(lag), abs=1e-12)
    assert cmd.omega_radps == pytest.approx(0.1 * math.sin(lag) / D, abs=1e-12)


def _on_arc_behind(ref, delta: float, radius: float):
    """The pose whose P is on the arc (centre to the left) ``delta`` of arc behind R, the body
    the steady lag behind P's own tangent."""
    theta_p = ref.heading_rad - delta / radius
    cx, cy = (
        ref.x_m - radius * math.sin(ref.heading_rad),
        ref.y_m + radius * math.cos(ref.heading_rad),
    )
    xp, yp = cx + radius * math.sin(theta_p), cy - radius * math.cos(theta_p)
    return pose_from_tracking_point(xp, yp, theta_p - ref.heading_lag_rad, D), theta_p


@pytest.mark.parametrize("delta", [0.003, -0.003, 0.008])
def test_p_behind_r_on_the_arc_is_moved_along_its_tangent(delta: float) -> None:
    # P on the path but δ behind R (k₁ = 0.5 s⁻¹ leaves 7-10 mm when an arc starts at
    # 0.3 m/s): P's commanded velocity, (v, dω) in the body frame, must be along P's tangent
    # and close δ at k₁ (eq. 23 alone turns to close e₂ = δ sin e₃*, sideways by k₂v_r·d·e₂)
    r, v = 0.27, 0.1
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.2), Arc(r, 5.0)])
    ref = with_heading_lag(reference_at(path, SpeedProfile(v), 10.0), heading_lag_profile(path, D))
    assert ref.heading_lag_rad == pytest.approx(math.asin(D / r), abs=1e-4)  # steady on the arc
    pose, theta_p = _on_arc_behind(ref, delta, r)
    g = Gains()
    cmd = kinematic_law(tracking_errors(pose, ref, D), ref, g, D)
    rel = theta_p - pose.heading_rad  # P's tangent in the body frame
    along = cmd.v_mps * math.cos(rel) + D * cmd.omega_radps * math.sin(rel)
    lateral = -cmd.v_mps * math.sin(rel) + D * cmd.omega_radps * math.cos(rel)
    # what is left is second order, k₂v_r·d·δ²/(2R cos e₃*) of P's speed: R's tangent line is
    # off the arc at P (a chord's sagitta), and the lateral pull sees that
    chord = g.k2 * v * D * delta**2 / (2 * r * math.cos(ref.heading_lag_rad))
    assert along == pytest.approx(v + g.k1 * delta, abs=0.05 * g.k1 * abs(delta) + chord)
    assert abs(lateral) <= 1.1 * chord + 1e-6
    eq23_lateral = g.k2 * v * D * delta * math.sin(ref.heading_lag_rad)
    assert abs(lateral) < 0.1 * abs(eq23_lateral)


def test_command_rate_with_the_lag_matches_numeric_derivative() -> None:
    # kinematic_law_rate's analytic ω̇_p and v̇_p (with the along-track terms) against the law
    # differenced along the robot's and the reference's motion, the lag carried by its rates
    from dataclasses import replace

    from wmrtrack.control.types import Pose, Twist

    r, v, a, h = 0.27, 0.1, -0.05, 1e-6
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.2), Arc(r, 3.0)])
    ref = with_heading_lag(reference_at(path, SpeedProfile(v), 2.3), heading_lag_profile(path, D))
    assert 0.02 < ref.heading_lag_rad < math.asin(D / r) - 0.01  # still relaxing: rates ≠ 0
    ref = replace(
        ref, accel_mps2=a, omega_dot_radps2=a * ref.curvature_1pm, heading_lag_accel_radps2=0.3
    )
    pose, tw = Pose(ref.x_m - 0.09, ref.y_m - 0.012, ref.heading_rad - 0.2), Twist(0.09, 0.5)

    def advance(p: Pose, vv: float, w: float) -> Pose:
        return Pose(
            p.x_m + vv * h * math.cos(p.heading_rad),
            p.y_m + vv * h * math.sin(p.heading_rad),
            p.heading_rad + w * h,
        )

    rp = advance(Pose(ref.x_m, ref.y_m, ref.heading_rad), v, ref.omega_radps)
    ref1 = replace(
        ref,
        x_m=rp.x_m,
        y_m=rp.y_m,
        heading_rad=rp.heading_rad,
        speed_mps=v + a * h,
        omega_radps=(v + a * h) * ref.curvature_1pm,
        s_m=ref.s_m + v * h,
        heading_lag_rad=ref.heading_lag_rad + ref.heading_lag_rate_radps * h,
        heading_lag_rate_radps=ref.heading_lag_rate_radps + 0.3 * h,
    )
    g = Gains()
    e0 = tracking_errors(pose, ref, D)
    c0 = kinematic_law(e0, ref, g, D)
    c1 = kinematic_law(
        tracking_errors(advance(pose, tw.v_mps, tw.omega_radps), ref1, D), ref1, g, D
    )
    rate = kinematic_law_rate(e0, tw, ref, g, D)
    assert rate.v_mps == pytest.approx((c1.v_mps - c0.v_mps) / h, rel=1e-3)
    assert rate.omega_radps == pytest.approx((c1.omega_radps - c0.omega_radps) / h, rel=1e-3)


def test_zero_lag_is_eq23_as_published_bit_for_bit() -> None:
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.3), Arc(0.27, 1.0)])
    ref = reference_at(path, SpeedProfile(0.1), 4.0)
    pose = pose_from_tracking_point(ref.x_m + 0.003, ref.y_m - 0.002, ref.heading_rad - 0.2, D)
    e = tracking_errors(pose, ref, D)
    g = Gains()
    cmd = kinematic_law(e, ref, g, D)
    assert cmd.omega_radps == (
        ref.omega_radps + g.k2 * ref.speed_mps * e.e2_m + g.k3 * math.sin(e.e3_rad)
    )


def _figures(scenario: str, lag: bool) -> dict:
    cfg = load_config(overrides=[f"control.curvature_lag={str(lag).lower()}"])
    sc = load_scenario(scenario)
    res = run_sim(cfg, sc)
    assert res.stop_reason == "path_end"
    return control_summary(records_to_columns(res.records), sc.path, cfg.reference, D)


@pytest.mark.parametrize("scenario", ["paper", "s-curve"])
def test_lag_removes_the_curvature_transient(scenario: str) -> None:
    """Default latency with compensation, true pose, 0.1 m/s (the issue's targets)."""
    paper, lag = _figures(scenario, False), _figures(scenario, True)
    assert lag["cross_track_rms_mm"] <= 0.15
    assert lag["cross_track_max_mm"] <= 0.5
    assert paper["cross_track_rms_mm"] >= 4 * lag["cross_track_rms_mm"]  # what it removes
    assert lag["settle_s"] == pytest.approx(paper["settle_s"], abs=0.05)
    assert lag["tau_max_nm"] <= paper["tau_max_nm"]
    assert lag["tau_max_after_settle_nm"] <= paper["tau_max_after_settle_nm"]
    assert lag["torque_chatter_nm_rms"] <= paper["torque_chatter_nm_rms"]
    assert abs(lag["e3_steady_on_arc_deg"] - paper["e3_steady_on_arc_deg"]) < 0.2


def _fast_figures(scenario: str, lag: bool) -> dict:
    from wmrtrack.app.controller_figures import controller_figures

    cfg = load_config(
        overrides=[f"control.curvature_lag={str(lag).lower()}", "reference.speed_mps=0.3"]
    )
    sc = load_scenario(scenario)
    res = run_sim(cfg, sc)
    assert res.stop_reason == "path_end"
    return controller_figures(records_to_columns(res.records), sc.path, "paper", D, 0.3)


@pytest.mark.parametrize("scenario", ["paper", "tight-turn"])
def test_lag_keeps_p_on_the_arc_at_0_3_mps(scenario: str) -> None:
    """The issue's 0.3 m/s targets (≤ 0.6 mm RMS, ≤ 1.0 mm max; true pose, default latency
    with compensation). k₁ = 0.5 s⁻¹ has not closed the start's along-track error when the
    arc begins at this speed, so the law never settles and the figures run from the first
    curvature change (app/controller_figures.py): what the along-track terms of the
    kinematic law are for (1.1 / 2.1 mm RMS without them)."""
    exact, lag = _fast_figures(scenario, False), _fast_figures(scenario, True)
    assert lag["tracked_rms_mm"] <= 0.6
    assert lag["tracked_max_mm"] <= 1.0
    assert exact["tracked_rms_mm"] >= 4 * lag["tracked_rms_mm"]
    assert lag["tau_peak_after_settle_nm"] <= exact["tau_peak_after_settle_nm"]
    assert lag["chatter_nm"] <= exact["chatter_nm"]


@pytest.mark.parametrize("scenario", ["paper", "s-curve"])
def test_lag_meets_its_targets_on_the_path_vision_measures(scenario: str) -> None:
    """The issue's target with the path as vision measures it (synthetic camera, its survey
    and its marker poses; 0.1 m/s, seed 0): ≤ 0.25 mm RMS and ≤ 1.0 mm max of the true P
    against the true tape. The measured path's curvature is smoothed over 20 mm
    (app/perception.py); 40 mm left the S-curve at 0.26 / 1.19 mm."""
    from wmrtrack.app.commands.sim import run_headless
    from wmrtrack.app.controller_figures import controller_figures

    cfg, sc = load_config(), load_scenario(scenario)
    res = run_headless(cfg, sc, "synthetic")
    assert res.stop_reason == "path_end"
    cols = records_to_columns(res.records)
    f = controller_figures(cols, sc.path, "paper", D, 0.1)
    assert f["tracked_rms_mm"] <= 0.25
    assert f["tracked_max_mm"] <= 1.0
    # the benchmark's settle is the run's own (summary.json's): judged up to where the
    # measured path's smoothed curvature starts the reference turning, before the tape does
    settle = control_summary(cols, sc.path, cfg.reference, D)["settle_s"]
    assert settle is not None and f["settle_s"] == pytest.approx(settle, abs=1e-3)


def test_paper_exact_ignores_the_switch() -> None:
    cfg = load_config(overrides=["control.curvature_lag=true", "control.controller='paper-exact'"])
    assert not cfg.control.uses_heading_lag
    assert np.isfinite(D)
