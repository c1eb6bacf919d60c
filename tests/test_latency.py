"""Camera latency in the closed loop: the acceptance bounds of the latency issue, on the paper
scenario with the true pose (camera none), default config with only the timing changed.

The full table (every latency, seeds 0–4, the synthetic camera) is benchmarks/bench_latency.py;
these are its corners, cheap enough for the suite.
"""

from __future__ import annotations

import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.config import load_config
from wmrtrack.app.runlog import records_to_columns
from wmrtrack.app.sim.loop import run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary, true_error_columns

SCENARIO = load_scenario("paper")
FRAME_S = 1.0 / 30.0
ODOMETRY_ERRORS = [
    "sim.wheel_radius_error_right=0.02",
    "sim.half_axle_error=0.03",
    "sim.wheel_slip_noise=0.02",
]


def _run(frames: float, *extra: str):
    cfg = load_config(overrides=[f"sim.camera_latency_s={frames * FRAME_S!r}", *extra])
    res = run_sim(cfg, SCENARIO)
    cols = records_to_columns(res.records)
    return res, cols, control_summary(cols, SCENARIO.path, cfg.reference, cfg.robot.point_offset_m)


@pytest.mark.parametrize(
    ("frames", "extra"),
    [
        (10, []),  # 333 ms
        (5, ["sim.frame_drop=0.05", "sim.seed=1"]),
        (10, ["sim.frame_drop=0.05", "sim.seed=3"]),
    ],
    ids=["10-frames", "5-frames-5%-drops", "10-frames-5%-drops"],
)
def test_compensated_loop_meets_the_bounds_up_to_ten_frames(frames: int, extra: list[str]) -> None:
    res, _, s = _run(frames, *extra)
    assert res.stop_reason == "path_end"
    assert s["settle_s"] is not None and s["settle_s"] <= 5.0
    assert s["cross_track_rms_mm"] <= 0.9
    assert s["cross_track_max_mm"] <= 3.5


def test_without_compensation_five_frames_never_settle() -> None:
    """What the compensation is for: the paper's law on a 167 ms old pose."""
    _, _, s = _run(5, "estimator.delay_compensation=false")
    assert s["settle_s"] is None


def test_odometry_errors_cost_little() -> None:
    res, _, s = _run(10, *ODOMETRY_ERRORS)
    assert res.stop_reason == "path_end"
    assert s["cross_track_rms_mm"] <= 1.1
    assert s["cross_track_max_mm"] <= 3.5


def test_encoder_quantisation_does_not_become_torque_chatter() -> None:
    _, _, observed = _run(2)  # the default: 1024-count encoders, the twist observer at 5 Hz
    _, _, raw = _run(2, "estimator.wheel_speed_cutoff_hz=0.0")
    assert observed["torque_chatter_nm_rms"] <= 0.05
    assert raw["torque_chatter_nm_rms"] > 3 * observed["torque_chatter_nm_rms"]
    assert observed["cross_track_rms_mm"] <= 0.9


@pytest.mark.parametrize("assumed", [9, 11])
def test_an_assumed_latency_one_frame_off_still_converges(assumed: int) -> None:
    """33 ms off: the carried pose is up to v_r·33 ms ≈ 3.3 mm ahead or behind, an along-track
    offset that k1 = 0.5 s⁻¹ works off slowly; across the path the robot still converges and
    nothing stops (bench_latency.py prints the figures)."""
    res, cols, _ = _run(10, f"camera.latency_s={assumed * FRAME_S!r}")
    assert res.stop_reason == "path_end"
    e1, e2, _ = true_error_columns(cols, 0.08)
    t = cols["t_s"]
    late = (t > 3.0) & (t < 4.5)  # on the straight, before the arc
    assert np.max(np.abs(e2[late])) < 1e-3
    assert np.max(np.abs(e1[late])) < 8e-3  # a bounded offset, not a divergence
    assert abs(e1[late][-1]) <= abs(e1[late][0]) + 1e-4  # and not growing


def test_the_run_starts_with_the_first_pose_and_counts_arrivals() -> None:
    """8 frames (267 ms) exceed the 0.2 s marker timeout and the 3-frame stall limit: both
    count from the first pose's arrival, and marker_lost from arrivals, not from the age."""
    res, cols, s = _run(8)
    assert res.stop_reason == "path_end"
    tracking = cols["t_s"][cols["phase"] == "tracking"]
    assert tracking[0] == pytest.approx(8 * FRAME_S, abs=0.01)
    assert s["settle_s"] is not None


def test_sim_reports_the_latency_it_had(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    argv = ["sim", "--camera", "none", "--seconds", "1", "--latency-ms", "100", "--quiet"]
    assert main([*argv, "--no-plots", "--out", str(out)]) == 0
    import json

    lat = json.loads((out / "summary.json").read_text())["latency_ms"]
    assert lat["exposure_to_grab"]["p50"] == pytest.approx(100.0, abs=3.0)
    assert lat["pose_to_command"]["p99"] <= 5.0 + 1e-6  # the next 200 Hz tick
    assert lat["total"]["p50"] == pytest.approx(100.0 + 2.5, abs=3.0)


def test_latency_in_frames_and_in_ms_are_one_setting(tmp_path, capsys) -> None:
    argv = ["sim", "--camera", "none", "--latency-frames", "2", "--latency-ms", "50"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert "not allowed with" in capsys.readouterr().err
