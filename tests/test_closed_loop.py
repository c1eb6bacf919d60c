"""Closed-loop runs of the paper scenario with the true pose (camera none).

Figures asserted here are the issue's acceptance bounds; the achieved values are printed by
`wmrtrack sim` and benchmarks/bench_sim.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.app.config import load_config
from wmrtrack.app.runlog import records_to_columns
from wmrtrack.app.sim.loop import CONTINUOUS, run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary, settle_judged_until, true_error_columns

SCENARIO = load_scenario("paper")
D = 0.08
ARC_E3_DEG = math.degrees(math.asin(D / 0.27))


def _run(overrides: list[str]):
    cfg = load_config(overrides=overrides)
    res = run_sim(cfg, SCENARIO)
    cols = records_to_columns(res.records)
    return res, cols, control_summary(cols, SCENARIO.path, cfg.reference, D)


@pytest.fixture(scope="module")
def continuous():
    return _run(list(CONTINUOUS))


@pytest.fixture(scope="module")
def two_rate():
    return _run([])


def test_lyapunov_never_increases_on_the_straight(continuous) -> None:
    _, cols, _ = continuous
    e1, e2, e3 = true_error_columns(cols, D)
    v_o = 0.5 * e1**2 + 0.5 * e2**2 + (1 - np.cos(e3)) / 1000.0
    t = cols["t_s"]
    straight = (t >= 0.2) & (t < 5.0)  # the first curvature change is at 0.5 m / 0.1 m/s
    assert np.max(np.diff(v_o[straight])) <= 1e-12
    assert v_o[straight][-1] < 0.01 * v_o[0]


@pytest.mark.parametrize("fixture", ["continuous", "two_rate"])
def test_paper_scenario_figures(fixture: str, request) -> None:
    res, _, s = request.getfixturevalue(fixture)
    assert s["settle_s"] is not None and s["settle_s"] <= 6.0
    assert abs(s["e3_steady_on_arc_deg"] - ARC_E3_DEG) <= 1.0
    assert s["cross_track_rms_mm"] <= 2.0
    assert s["v_max_dev_from_vr_after_settle"] <= 0.10
    assert res.stop_reason == "path_end"


def test_robot_comes_to_rest_and_is_disarmed_at_the_path_end(two_rate) -> None:
    res, _, _ = two_rate
    last = res.records[-1]
    assert last.phase == "stopped"
    assert (last.tau_r_nm, last.tau_l_nm) == (0.0, 0.0)
    assert abs(last.v_mps) < 0.01
    # P ends near the path's end point
    end = SCENARIO.path.at(SCENARIO.path.length_m)
    px = last.true_x_m + D * math.cos(last.true_heading_rad)
    py = last.true_y_m + D * math.sin(last.true_heading_rad)
    assert math.hypot(px - end.x_m, py - end.y_m) < 0.01


@pytest.mark.parametrize(
    "overrides",
    [
        ["sim.mass_factor=0.8", "sim.inertia_factor=0.8"],
        ["sim.mass_factor=1.2", "sim.inertia_factor=1.2"],
        ["sim.camera_latency_s=0.0333333"],
        ["sim.camera_latency_s=0.0666667"],
        ["sim.pose_noise_m=0.0005", f"sim.heading_noise_rad={math.radians(0.2)}"],
    ],
    ids=["mass-20%", "mass+20%", "latency1", "latency2", "noise"],
)
def test_still_converges_under_mismatch_latency_and_noise(overrides: list[str]) -> None:
    res, _, s = _run(overrides)
    assert res.stop_reason == "path_end"
    assert s["settle_s"] is not None and s["settle_s"] <= 6.0
    assert s["cross_track_rms_mm"] <= 2.0
    assert abs(s["e3_steady_on_arc_deg"] - ARC_E3_DEG) <= 1.0


def test_same_seed_same_run_other_seed_other_noise() -> None:
    noisy = ["sim.pose_noise_m=0.0005"]
    a = _run([*noisy, "sim.seed=1"])[1]
    b = _run([*noisy, "sim.seed=1"])[1]
    c = _run([*noisy, "sim.seed=2"])[1]
    assert np.array_equal(a["x_m"], b["x_m"], equal_nan=True)
    assert not np.array_equal(a["x_m"], c["x_m"], equal_nan=True)


def test_protocol_link_matches_the_direct_link() -> None:
    """The default sim speaks the STM32 protocol; it must not change the control result."""
    assert load_config().sim.link == "protocol"
    _, proto, s_proto = _run([])
    _, direct, s_direct = _run(["sim.link='direct'"])
    assert s_proto["settle_s"] == pytest.approx(s_direct["settle_s"], abs=0.2)
    assert s_proto["cross_track_rms_mm"] == pytest.approx(s_direct["cross_track_rms_mm"], abs=0.1)
    n = min(len(proto["t_s"]), len(direct["t_s"]))
    assert np.nanmax(np.abs(proto["true_x_m"][:n] - direct["true_x_m"][:n])) < 2e-3


@pytest.mark.parametrize("speed", [0.1, 0.3])
def test_settling_is_judged_up_to_the_turn_not_the_curvature_noise(speed: float) -> None:
    """A measured path's curvature noise (±0.45 m⁻¹, as vision's on the paper scenario) is
    not a turn at any speed; its smoothed step into the first arc is, where it has risen by a
    quarter of the step (an ω_r threshold took 0.3 m/s noise for a turn at the first tick)."""
    from wmrtrack.control.path import Arc, Line, ReferencePath

    path = ReferencePath.from_segments((0.0, 0.0), 0.0, [Line(0.5), Arc(0.27, math.pi / 2)])
    kappa = 1.0 / 0.27
    t = np.arange(0.0, 0.8 / speed, 0.005)
    s = speed * t
    joint_s = 0.5 / speed
    ramp = np.clip((s - 0.46) / 0.08, 0.0, 1.0)  # the step smoothed over 0.46-0.54 m
    noise = 0.45 * np.sin(2 * math.pi * s / 0.03)
    cols = {
        "t_s": t,
        "v_r_mps": np.full(len(t), speed),
        "omega_r_radps": speed * (kappa * ramp + noise),
    }
    until = settle_judged_until(cols, path, joint_s)
    # a quarter of the step reached at about s = 0.46 + 0.08/4 (the noise moves it a little)
    assert 0.465 / speed <= until <= 0.495 / speed
    # on a path with no joints (a measured one): from R = 2 m of curvature
    flat = ReferencePath.from_polyline(np.column_stack([np.linspace(0, 1, 200), np.zeros(200)]))
    assert settle_judged_until(cols, flat, t[-1]) == pytest.approx(
        t[np.nonzero(np.abs(cols["omega_r_radps"]) > 0.5 * speed)[0][0]]
    )
