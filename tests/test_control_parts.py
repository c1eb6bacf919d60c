"""Limits, reference path geometry and the moving reference point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.control.model import RobotParams
from wmrtrack.control.path import Arc, Line, PathError, ReferencePath
from wmrtrack.control.reference import SpeedProfile, arc_length_at, reference_at, time_to_stop
from wmrtrack.control.saturation import limit_torques, limit_twist
from wmrtrack.control.tracker import inner_step, outer_step
from wmrtrack.control.types import Gains, Limits, Pose, Torques, Twist

LIM = Limits(v_max_mps=0.5, omega_max_radps=3.0, torque_max_nm=2.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_become_zero(bad: float) -> None:
    assert limit_twist(Twist(bad, 1.0), LIM) == Twist(0.0, 1.0)
    assert limit_torques(Torques(bad, 1.0), LIM) == Torques(0.0, 0.0)


def test_torque_limit_keeps_the_ratio() -> None:
    t = limit_torques(Torques(4.0, -1.0), LIM)
    assert (t.right_nm, t.left_nm) == pytest.approx((2.0, -0.5))
    assert limit_torques(Torques(1.0, -1.5), LIM) == Torques(1.0, -1.5)
    assert limit_twist(Twist(0.9, -7.0), LIM) == Twist(0.5, -3.0)


def test_outer_and_inner_steps_never_emit_non_finite_torque() -> None:
    p, g = RobotParams(), Gains()
    ref = reference_at(ReferencePath.from_segments((0, 0), 0, [Line(1.0)]), SpeedProfile(), 1.0)
    outer = outer_step(Pose(math.nan, 0.0, 0.0), ref, Twist(0.0, 0.0), g, LIM, p)
    _, tau = inner_step(outer, Twist(math.nan, 0.0), g, LIM, p)
    assert tau == Torques(0.0, 0.0)


def test_line_then_arc_geometry() -> None:
    path = ReferencePath.from_segments((0.28, 0.40), 0.0, [Line(0.5), Arc(0.27, math.pi)])
    assert path.length_m == pytest.approx(0.5 + 0.27 * math.pi)
    mid_line = path.at(0.25)
    assert (mid_line.x_m, mid_line.y_m, mid_line.heading_rad) == pytest.approx((0.53, 0.40, 0.0))
    assert mid_line.curvature_1pm == 0.0
    # a quarter of the way round the left arc, centred at (0.78, 0.67)
    q = path.at(0.5 + 0.27 * math.pi / 2)
    assert (q.x_m, q.y_m) == pytest.approx((0.78 + 0.27, 0.67), abs=1e-6)
    assert q.heading_rad == pytest.approx(math.pi / 2, abs=1e-6)
    assert q.curvature_1pm == pytest.approx(1 / 0.27)
    end = path.at(1e9)  # clamped
    assert (end.x_m, end.y_m) == pytest.approx((0.78, 0.94), abs=1e-6)
    assert path.curvature_changes_m() == pytest.approx([0.5])
    assert path.distance_to(0.53, 0.41)[0] == pytest.approx(0.01)
    assert path.distance_to(0.78, 0.67)[0] == pytest.approx(0.27, abs=1e-6)


def test_polyline_path_estimates_heading_and_curvature() -> None:
    th = np.linspace(0, math.pi / 2, 300)
    pts = np.column_stack([0.5 * np.sin(th), 0.5 * (1 - np.cos(th))])
    path = ReferencePath.from_polyline(pts, smooth_m=0.01)
    mid = path.at(path.length_m / 2)
    assert mid.heading_rad == pytest.approx(math.pi / 4, abs=1e-3)
    assert mid.curvature_1pm == pytest.approx(2.0, rel=0.01)


@pytest.mark.parametrize("segments", [[], [Line(0.0)], [Arc(0.0, 1.0)], [Arc(0.3, 0.0)]])
def test_bad_paths_are_rejected(segments: list) -> None:
    with pytest.raises(PathError):
        ReferencePath.from_segments((0, 0), 0.0, segments)


def test_reference_cruises_then_stops_exactly_at_the_end() -> None:
    prof = SpeedProfile(speed_mps=0.1, decel_mps2=0.1)
    length = 1.0
    # braking takes v²/2a = 0.05 m and v/a = 1 s; it starts at (1 − 0.05)/0.1 = 9.5 s
    assert arc_length_at(5.0, length, prof) == pytest.approx((0.5, 0.1, 0.0))
    s, v, a = arc_length_at(10.0, length, prof)
    assert (s, v, a) == pytest.approx((0.95 + 0.05 - 0.0125, 0.05, -0.1))
    assert arc_length_at(10.5, length, prof) == (1.0, 0.0, 0.0)
    assert time_to_stop(length, prof) == pytest.approx(10.5)
    ts = np.linspace(0, 12, 2401)
    s_all = np.array([arc_length_at(t, length, prof)[0] for t in ts])
    assert np.all(np.diff(s_all) >= 0) and s_all[-1] == length
    path = ReferencePath.from_segments((0, 0), 0.0, [Line(0.5), Arc(0.25, 1.0)])
    on_arc = reference_at(path, prof, 6.0)
    assert on_arc.omega_radps == pytest.approx(0.1 / 0.25)
    assert reference_at(path, prof, 100.0).at_end


@pytest.mark.parametrize("shape", ["line", "arc"])
def test_polyline_path_keeps_the_heading_at_both_ends(shape: str) -> None:
    """Smoothing must not tilt the ends: the reference starts where the robot is aimed."""
    if shape == "line":
        s = np.linspace(0, 0.5, 101)
        pts = np.column_stack([0.1 + s * math.cos(0.3), 0.2 + s * math.sin(0.3)])
        start, end = 0.3, 0.3
    else:
        th = np.linspace(0, 1.0, 200)
        pts = np.column_stack([0.3 * np.sin(th), 0.3 * (1 - np.cos(th))])
        start, end = 0.0, 1.0
    path = ReferencePath.from_polyline(pts, smooth_m=0.04)
    assert path.at(0.0).heading_rad == pytest.approx(start, abs=0.01)
    assert path.at(path.length_m).heading_rad == pytest.approx(end, abs=0.01)
