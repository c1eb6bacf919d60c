"""Delay compensation's dead reckoning: exact arcs by hand, and every way the wheel record
cannot answer (a clear error, never a silently wrong pose)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from wmrtrack.app.odometry_buffer import OdometryBuffer
from wmrtrack.control.odometry import OdometryError, TwistSample, integrate_twist, propagate
from wmrtrack.control.types import Pose, Twist


def _close(a: Pose, b: Pose, tol: float = 1e-12) -> None:
    assert a.x_m == pytest.approx(b.x_m, abs=tol)
    assert a.y_m == pytest.approx(b.y_m, abs=tol)
    assert math.remainder(a.heading_rad - b.heading_rad, 2 * math.pi) == pytest.approx(0, abs=tol)


def test_constant_arc_by_hand() -> None:
    """v = 0.1 m/s, ω = 0.5 rad/s for 1 s from the origin: radius 0.2 m, turned 0.5 rad."""
    got = integrate_twist(Pose(0.0, 0.0, 0.0), Twist(0.1, 0.5), 1.0)
    _close(got, Pose(0.2 * math.sin(0.5), 0.2 * (1 - math.cos(0.5)), 0.5))


def test_half_circle_and_straight_line() -> None:
    # half a turn at radius R ends 2R to the left, facing back
    r = 0.3
    got = integrate_twist(Pose(1.0, 2.0, math.pi / 2), Twist(0.1, 0.1 / r), math.pi * r / 0.1)
    _close(got, Pose(1.0 - 2 * r, 2.0, -math.pi / 2), 1e-12)
    _close(
        integrate_twist(Pose(0, 0, math.pi / 4), Twist(0.2, 0.0), 0.5),
        Pose(0.1 / 2**0.5, 0.1 / 2**0.5, math.pi / 4),
    )
    # turning on the spot moves nothing
    _close(integrate_twist(Pose(0.5, 0.5, 0.0), Twist(0.0, 2.0), 0.25), Pose(0.5, 0.5, 0.5))


@given(
    v=st.floats(-0.5, 0.5),
    w=st.floats(-3.0, 3.0),
    n=st.integers(1, 40),
    dt=st.floats(1e-4, 0.05),
)
def test_splitting_an_interval_changes_nothing(v: float, w: float, n: int, dt: float) -> None:
    """At constant twist the exact arc composes: n steps of dt equal one step of n·dt."""
    one = integrate_twist(Pose(0.1, -0.2, 0.3), Twist(v, w), n * dt)
    many = Pose(0.1, -0.2, 0.3)
    for _ in range(n):
        many = integrate_twist(many, Twist(v, w), dt)
    _close(one, many, 1e-9)


def test_propagate_holds_each_sample_until_the_next() -> None:
    """Straight at 0.1 m/s for 0.1 s, then an arc, then straight again: by hand."""
    samples = [
        TwistSample(0.0, Twist(0.1, 0.0)),
        TwistSample(0.1, Twist(0.1, 1.0)),
        TwistSample(0.2, Twist(0.1, 0.0)),
    ]
    got = propagate(Pose(0.0, 0.0, 0.0), 0.05, 0.25, samples, max_gap_s=0.2)
    p = Pose(0.005, 0.0, 0.0)  # 0.05 s straight from the capture time to the second sample
    p = Pose(p.x_m + 0.1 * math.sin(0.1), p.y_m + 0.1 * (1 - math.cos(0.1)), 0.1)  # R = 0.1
    p = Pose(p.x_m + 0.005 * math.cos(0.1), p.y_m + 0.005 * math.sin(0.1), 0.1)
    _close(got, p, 1e-12)


def test_propagate_refuses_what_it_cannot_know() -> None:
    samples = [TwistSample(1.0, Twist(0.1, 0.0)), TwistSample(1.005, Twist(0.1, 0.0))]
    pose = Pose(0.0, 0.0, 0.0)
    with pytest.raises(OdometryError, match="no wheel record"):
        propagate(pose, 0.99, 1.01, samples, 0.02)  # captured before the first report
    with pytest.raises(OdometryError, match="backwards"):
        propagate(pose, 1.01, 1.0, samples, 0.02)
    with pytest.raises(OdometryError, match="gap"):
        propagate(pose, 1.001, 1.1, samples, 0.02)  # the last report is 95 ms old at 1.1 s
    with pytest.raises(OdometryError, match="order"):
        propagate(pose, 1.006, 1.008, [samples[1], samples[0]], 0.02)
    assert propagate(pose, 1.002, 1.002, samples, 0.02) == pose


def test_buffer_keeps_the_horizon_and_carries_a_pose() -> None:
    buf = OdometryBuffer(horizon_s=0.5, max_gap_s=0.02)
    for k in range(400):  # 2 s of reports at 200 Hz
        buf.add(k * 0.005, Twist(0.1, 0.0))
    assert buf.oldest_t_s is not None and 1.49 <= buf.oldest_t_s <= 1.5
    got = buf.predict(Pose(0.0, 0.0, 0.0), 1.9, 2.0)
    _close(got, Pose(0.01, 0.0, 0.0), 1e-12)


def test_buffer_edge_cases_are_errors() -> None:
    buf = OdometryBuffer(horizon_s=0.5, max_gap_s=0.02)
    for k in range(200):
        buf.add(k * 0.005, Twist(0.1, 0.0))
    with pytest.raises(OdometryError, match="older than the wheel record"):
        buf.predict(Pose(0, 0, 0), 0.2, 1.0)  # captured before what the buffer kept
    with pytest.raises(OdometryError, match="backwards"):
        buf.add(0.5, Twist(0.1, 0.0))
    buf.add(1.2, Twist(0.1, 0.0))  # reports resume after a 205 ms gap
    with pytest.raises(OdometryError, match="gap"):
        buf.predict(Pose(0, 0, 0), 0.9, 1.2)  # crossing the gap
    _close(buf.predict(Pose(0, 0, 0), 1.2, 1.21), Pose(0.001, 0.0, 0.0), 1e-12)
    with pytest.raises(ValueError):
        OdometryBuffer(0.0, 0.02)
