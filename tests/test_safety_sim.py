"""Safety behaviour in simulation (DESIGN.md, "Safety"): each way the loop must stop.

All through the default protocol link, so "disarmed" is the emulated board's own state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmrtrack.app.config import load_config
from wmrtrack.app.loop import PoseMeasurement, TrackingLoop
from wmrtrack.app.sim.loop import noisy_truth, plant_config, run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.types import Torques
from wmrtrack.drivers.sim.direct_sim_link import DirectSimLink
from wmrtrack.drivers.sim.emulated_board import BoardState
from wmrtrack.drivers.sim.plant import RobotPlant
from wmrtrack.drivers.sim.sim_link import ProtocolSimLink

SCENARIO = load_scenario("paper")


class _Recorder:
    """Keeps the protocol link run_sim creates, to look at the board afterwards."""

    def __init__(self, cfg, wrap=None):
        self.cfg, self.wrap, self.link = cfg, wrap, None

    def __call__(self, plant):
        self.link = ProtocolSimLink(plant, telemetry_rate_hz=self.cfg.rates.telemetry_hz)
        return self.wrap(self.link) if self.wrap else self.link


def _assert_stopped_safely(res, link: ProtocolSimLink) -> None:
    last = res.records[-1]
    assert last.phase == "stopped"
    assert (last.tau_r_nm, last.tau_l_nm) == (0.0, 0.0)
    assert link.board.state is not BoardState.ARMED
    assert link.plant.torque == Torques(0.0, 0.0)


def test_marker_lost_stops_within_the_timeout() -> None:
    cfg = load_config()
    truth = noisy_truth(cfg, np.random.default_rng(0))
    hidden_from = 3.0

    def measure(plant, t_s, t_believed_s):
        return None if t_s >= hidden_from else truth(plant, t_s, t_believed_s)

    rec = _Recorder(cfg)
    res = run_sim(cfg, SCENARIO, measure=measure, link_factory=rec)
    assert res.stop_reason == "marker_lost"
    # the last frame seen was exposed just before 3.0 s and arrived the camera's latency
    # (± jitter) later; marker_lost is 0.2 s without a pose arriving, + one telemetry tick
    lat, jit = cfg.sim.camera_latency_s, cfg.sim.frame_jitter_s
    t_stop = next(r.t_s for r in res.records if r.phase == "stopped")
    assert hidden_from - 1 / 30 + lat - jit + 0.2 <= t_stop <= hidden_from + lat + jit + 0.2 + 0.006
    _assert_stopped_safely(res, rec.link)


def test_marker_loss_does_not_resume_when_the_marker_returns() -> None:
    cfg = load_config()
    truth = noisy_truth(cfg, np.random.default_rng(0))

    def measure(plant, t_s, t_believed_s):
        return None if 2.0 <= t_s < 2.5 else truth(plant, t_s, t_believed_s)

    rec = _Recorder(cfg)
    res = run_sim(cfg, SCENARIO, measure=measure, link_factory=rec, duration_s=4.0)
    assert res.stop_reason == "marker_lost"
    assert all(r.phase == "stopped" for r in res.records if r.t_s > 2.3)
    _assert_stopped_safely(res, rec.link)


class _StaleAfter:
    """A link whose telemetry freezes at t_freeze (a board that went quiet)."""

    def __init__(self, link: ProtocolSimLink, t_freeze: float) -> None:
        self._link, self._t_freeze, self._frozen = link, t_freeze, None
        self.plant = link.plant

    def __getattr__(self, name):
        return getattr(self._link, name)

    def telemetry(self):
        if self._link.t_s < self._t_freeze:
            self._frozen = self._link.telemetry()
        return self._frozen


def test_stale_telemetry_stops_torque() -> None:
    cfg = load_config()
    rec = _Recorder(cfg, wrap=lambda link: _StaleAfter(link, 2.0))
    res = run_sim(cfg, SCENARIO, link_factory=rec, duration_s=4.0)
    assert res.stop_reason == "telemetry_stale"
    t_stop = next(r.t_s for r in res.records if r.phase == "stopped")
    assert 2.0 + cfg.safety.telemetry_stale_s - 0.006 <= t_stop <= 2.0 + 0.05 + 0.006
    _assert_stopped_safely(res, rec.link)


@pytest.mark.parametrize("exc", [RuntimeError("vision crashed"), KeyboardInterrupt()])
def test_exception_or_ctrl_c_zeroes_torque_and_disarms(exc: BaseException) -> None:
    cfg = load_config()
    truth = noisy_truth(cfg, np.random.default_rng(0))

    def measure(plant, t_s, t_believed_s):
        if t_s >= 1.0:
            raise exc
        return truth(plant, t_s, t_believed_s)

    rec = _Recorder(cfg)
    with pytest.raises(type(exc)):
        run_sim(cfg, SCENARIO, measure=measure, link_factory=rec)
    assert rec.link.board.state is not BoardState.ARMED
    assert rec.link.plant.torque == Torques(0.0, 0.0)


class _DropTorqueAfter(_StaleAfter):
    """Torque frames stop reaching the board at t_drop (a cut TX wire): its watchdog trips."""

    def telemetry(self):
        return self._link.telemetry()

    def send_torque(self, tau_r_nm: float, tau_l_nm: float) -> bool:
        if self._link.t_s >= self._t_freeze:
            return True  # "sent", never arrives
        return self._link.send_torque(tau_r_nm, tau_l_nm)


def test_board_watchdog_disarm_stops_the_loop() -> None:
    cfg = load_config()
    rec = _Recorder(cfg, wrap=lambda link: _DropTorqueAfter(link, 2.0))
    res = run_sim(cfg, SCENARIO, link_factory=rec, duration_s=4.0)
    assert res.stop_reason == "board_disarmed"
    t_stop = next(r.t_s for r in res.records if r.phase == "stopped")
    # the last torque arrived one 5 ms tick before 2.0 s; the board's 100 ms watchdog trips,
    # then one telemetry period later the host hears about it
    assert 2.0 - 0.005 + 0.1 - 1e-6 <= t_stop <= 2.0 + 0.1 + 0.011
    _assert_stopped_safely(res, rec.link)


def test_camera_stall_stops_the_loop() -> None:
    """Frames stop coming while telemetry goes on: stop after camera_stall_periods (3.5)."""
    cfg = load_config()
    plant = RobotPlant(plant_config(cfg), SCENARIO.start_pose(0.08))
    link = DirectSimLink(plant)
    loop = TrackingLoop(cfg, SCENARIO.path, link)
    loop.start(0.0)
    t, last_frame = 0.0, 0.0
    while loop.running and t < 2.0:
        if t < 1.0 and t - last_frame >= 1 / 30 - 1e-9:
            loop.on_frame(PoseMeasurement(plant.pose, t), t)
            last_frame = t
        loop.on_telemetry(link.telemetry(), t)
        link.advance(0.005)
        t = plant.t_s
    assert loop.stop_reason == "camera_stalled"
    stall_s = cfg.safety.camera_stall_periods / cfg.rates.camera_hz
    assert last_frame + stall_s <= t <= last_frame + stall_s + 0.011
    assert not link.armed and plant.torque.right_nm == 0.0


def test_non_finite_pose_never_reaches_the_motors() -> None:
    cfg = load_config()
    truth = noisy_truth(cfg, np.random.default_rng(0))

    def measure(plant, t_s, t_believed_s):
        m = truth(plant, t_s, t_believed_s)
        if 1.0 <= t_s < 1.05:
            bad = m.pose.__class__(math.nan, m.pose.y_m, m.pose.heading_rad)
            return PoseMeasurement(bad, t_believed_s)
        return m

    res = run_sim(cfg, SCENARIO, measure=measure, duration_s=2.0)
    assert all(math.isfinite(r.tau_r_nm) and math.isfinite(r.tau_l_nm) for r in res.records)


def test_a_pose_dated_seconds_ago_is_a_clear_stop() -> None:
    """A camera whose timestamps are on another clock (a frame dated seconds ago): the
    pose arrives on time but is far older than the assumed latency allows, so the loop
    stops (marker_lost, saying how old) with zero torque at the first such frame rather
    than steer on a pose it cannot place in time. (It is also older than the wheel record
    odometry could carry it through; the age is checked first, as it is whether or not
    delay compensation is on.)"""
    cfg = load_config()
    plant = RobotPlant(plant_config(cfg), SCENARIO.start_pose(0.08))
    link = DirectSimLink(plant)
    loop = TrackingLoop(cfg, SCENARIO.path, link)
    loop.start(0.0)
    t, last_frame, skew = 0.0, -1.0, 0.0
    while loop.running and t < 4.0:
        if t - last_frame >= 1 / 30 - 1e-9:
            if t >= 2.0:
                skew = 3.0  # from here each frame says it was exposed 3 s ago
            loop.on_frame(PoseMeasurement(plant.pose, t - skew), t)
            last_frame = t
        loop.on_telemetry(link.telemetry(), t)
        link.advance(0.005)
        t = plant.t_s
    assert loop.stop_reason == "marker_lost"
    assert "taken 3.000 s ago" in loop.stop_detail
    assert 2.0 <= t <= 2.0 + 1 / 30 + 0.011  # at the first such frame
    assert not link.armed and plant.torque == Torques(0.0, 0.0)
