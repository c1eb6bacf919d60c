"""The peer controllers (control/controllers.py) in the same closed loop as the paper's law:
each follows the paper scenario to its end with the default latency and compensation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.app.config import load_config
from wmrtrack.app.runlog import records_to_columns
from wmrtrack.app.sim.loop import run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.controllers import KanayamaGains, kanayama_law
from wmrtrack.control.path import Line, ReferencePath
from wmrtrack.control.reference import SpeedProfile, reference_at
from wmrtrack.control.types import Pose, Twist


def test_kanayama_on_the_reference_posture_commands_the_reference_motion() -> None:
    path = ReferencePath.from_segments((0, 0), 0, [Line(1.0)])
    ref = reference_at(path, SpeedProfile(0.1), 2.0)
    _, cmd, _ = kanayama_law(
        Pose(ref.x_m, ref.y_m, ref.heading_rad), ref, Twist(0.1, 0), KanayamaGains()
    )
    assert (cmd.v_mps, cmd.omega_radps) == pytest.approx((0.1, 0.0))
    # left of the path (e_y < 0 in the robot frame): turn right
    _, cmd, _ = kanayama_law(
        Pose(ref.x_m, ref.y_m + 0.01, 0.0), ref, Twist(0.1, 0), KanayamaGains()
    )
    assert cmd.omega_radps < 0


@pytest.mark.parametrize("controller", ["kanayama", "rpp", "stanley"])
def test_peer_follows_the_paper_scenario_to_its_end(controller: str) -> None:
    cfg = load_config(overrides=[f"control.controller={controller!r}"])
    sc = load_scenario("paper")
    res = run_sim(cfg, sc)
    assert res.stop_reason == "path_end"
    cols = records_to_columns(res.records)
    x, y, h = cols["true_x_m"], cols["true_y_m"], cols["true_heading_rad"]
    d = cfg.robot.point_offset_m
    tracked = (
        (x, y) if controller in ("kanayama", "rpp") else (x + d * np.cos(h), y + d * np.sin(h))
    )
    late = cols["t_s"] > 5.0
    cross = sc.path.distance_to(tracked[0][late], tracked[1][late])
    assert math.sqrt(np.mean(cross**2)) < 3e-3
    end = sc.path.at(sc.path.length_m)
    assert math.hypot(tracked[0][-1] - end.x_m, tracked[1][-1] - end.y_m) < 0.01
