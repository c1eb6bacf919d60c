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
from wmrtrack.control.laws import kinematic_law, pose_from_tracking_point, tracking_errors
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
    cmd = kinematic_law(e, ref, Gains())
    lag = ref.heading_lag_rad
    assert cmd.v_mps == pytest.approx(0.1 * math.cos(lag), abs=1e-12)
    assert cmd.omega_radps == pytest.approx(0.1 * math.sin(lag) / D, abs=1e-12)


def test_zero_lag_is_eq23_as_published_bit_for_bit() -> None:
    path = ReferencePath.from_segments((0, 0), 0, [Line(0.3), Arc(0.27, 1.0)])
    ref = reference_at(path, SpeedProfile(0.1), 4.0)
    pose = pose_from_tracking_point(ref.x_m + 0.003, ref.y_m - 0.002, ref.heading_rad - 0.2, D)
    e = tracking_errors(pose, ref, D)
    g = Gains()
    cmd = kinematic_law(e, ref, g)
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


def test_paper_exact_ignores_the_switch() -> None:
    cfg = load_config(overrides=["control.curvature_lag=true", "control.controller='paper-exact'"])
    assert not cfg.control.uses_heading_lag
    assert np.isfinite(D)
