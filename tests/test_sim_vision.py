"""`wmrtrack sim` with its default synthetic camera: the paper scenario through rendered
frames, vision, the protocol and the emulated board, held to the issue's bounds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.config import load_config


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    assert main(["sim", "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


@pytest.fixture(scope="module")
def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_default_sim_uses_the_synthetic_camera(summary: dict) -> None:
    assert summary["camera"] == "synthetic" and summary["stop_reason"] == "path_end"


def test_follows_the_paper_path_through_vision(summary: dict) -> None:
    assert summary["scored_on"] == "true pose"
    assert summary["settle_s"] is not None and summary["settle_s"] <= 6.0
    assert summary["cross_track_rms_mm"] <= 2.0


def test_vision_figures_against_the_renderers_truth(summary: dict) -> None:
    v = summary["vision"]
    assert v["frames"] > 350 and v["frames_no_marker"] == 0 and v["frames_rejected"] == 0
    assert v["marker_position_error_mm"]["mean"] <= 0.5
    assert v["marker_position_error_mm"]["max"] <= 2.0
    assert v["marker_heading_error_deg"]["max"] <= 1.0
    assert v["path_error_mm"]["mean"] <= 1.0
    assert abs(v["path_error_mm"]["length_m"] / v["path_error_mm"]["true_length_m"] - 1) < 0.01
    # a pose is used until the next arrives: at most the latency + jitter + a frame + a tick
    sim = load_config().sim
    age_bound_ms = (sim.camera_latency_s + sim.frame_jitter_s + 1 / 30 + 1 / 200) * 1e3
    assert summary["latency"]["pose_age_max_ms"] <= age_bound_ms


def test_writes_what_vision_saw(out: Path, summary: dict) -> None:
    """vision.csv: one row per frame, the pose and the truth; path.csv: the centreline."""
    from wmrtrack.app.sim.scenario import load_scenario
    from wmrtrack.app.vision_log import read_vision_csv

    v = read_vision_csv(out / "vision.csv")
    assert len(v["index"]) == summary["vision"]["frames"]
    assert np.all(np.diff(v["t_capture_s"]) > 0)
    found = v["marker_found"]
    assert found.all()
    err = np.hypot(v["x_m"] - v["true_x_m"], v["y_m"] - v["true_y_m"]) * 1e3
    assert np.allclose(err, v["pos_err_mm"], atol=1e-6)
    assert np.nanmax(err) <= 2.0
    path = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    truth = load_scenario("paper").path
    d = truth.distance_to(path[:, 0], path[:, 1])
    assert d.mean() <= 1e-3 and len(path) > 100
    # ordered from the start: the first point is the end nearest the robot's start
    assert np.hypot(*(path[0] - (truth.points_m[0]))) < np.hypot(*(path[-1] - truth.points_m[0]))
