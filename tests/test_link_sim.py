"""ProtocolSimLink: host driver + emulated board + plant over an in-memory pipe, sim time."""

from __future__ import annotations

import math

import pytest

from wmrtrack.control.types import Pose, Torques
from wmrtrack.drivers.protocol import BoardState, FaultBits
from wmrtrack.drivers.sim.emulated_board import BoardConfig
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.sim.sim_link import ProtocolSimLink


def make(**kw) -> ProtocolSimLink:
    return ProtocolSimLink(RobotPlant(PlantConfig(), Pose(0.0, 0.0, 0.0)), **kw)


def drive(link: ProtocolSimLink, seconds: float, tau=(0.2, 0.1), dt_s: float = 0.005) -> list:
    """The lead's sim loop: every dt read telemetry, send torques, advance."""
    out = []
    for _ in range(round(seconds / dt_s)):
        out.append(link.telemetry())
        link.send_torque(*tau)
        link.advance(dt_s)
    return out


def test_same_seed_same_run_other_seed_other_noise() -> None:
    runs = []
    for seed in (3, 3, 4):
        link = make(seed=seed, telemetry_noise_radps=0.05)
        link.advance(0.01)
        link.arm()
        runs.append((drive(link, 0.5), link.plant.pose))
    assert runs[0] == runs[1]
    assert runs[0][0] != runs[2][0]


@pytest.mark.parametrize("rate_hz", [100.0, 200.0, 500.0])
def test_telemetry_reports_the_plant_at_the_board_rate(rate_hz: float) -> None:
    link = make(telemetry_rate_hz=rate_hz)
    link.advance(0.01)
    link.arm()
    drive(link, 1.0)
    tel = link.telemetry()
    w = link.plant.wheel_speeds
    assert tel.armed and tel.right_radps > 0.0
    # the report is at most one telemetry period old; the wheels accelerate slowly
    assert tel.right_radps == pytest.approx(w.right_radps, rel=0.02)
    assert link.health().telemetry_rate_hz == pytest.approx(rate_hz, rel=0.01)
    # torques cross the wire as float32
    assert link.plant.torque.right_nm == pytest.approx(0.2, rel=1e-6)
    assert link.plant.torque.left_nm == pytest.approx(0.1, rel=1e-6)


def test_commands_stop_watchdog_zeroes_torque_and_rearming_needs_clear_fault() -> None:
    link = make()
    link.advance(0.01)
    link.arm()
    drive(link, 0.2)
    t_last = link.t_s - 0.005  # drive() sent its last torque one step before returning
    while link.plant.torque != Torques(0.0, 0.0):
        link.advance(0.001)
    assert link.t_s - t_last == pytest.approx(0.1, abs=0.0011)
    link.advance(0.01)
    h = link.health()
    assert h.board_state is BoardState.FAULT and h.faults == FaultBits.WATCHDOG | FaultBits.RESET
    assert "clear_fault" in h.refusal
    link.arm()  # without clear_fault: the board says no
    link.advance(0.01)
    assert link.send_torque(0.2, 0.2) is False
    assert "FAULT_LATCHED" in link.health().refusal
    link.clear_fault()
    link.arm()
    link.advance(0.01)
    assert link.send_torque(0.25, 0.25) is True
    link.advance(0.001)
    assert link.plant.torque == Torques(0.25, 0.25)


def test_stale_telemetry_stops_torque_and_says_why() -> None:
    link = make(telemetry_rate_hz=10.0)  # a period longer than the 50 ms freshness limit
    link.advance(0.01)  # telemetry at t = 0, the next at 0.1 s
    link.arm()
    assert link.send_torque(0.1, 0.1) is True  # report 10 ms old
    link.advance(0.04)
    assert link.send_torque(0.1, 0.1) is True  # 50 ms: at the limit, still fresh
    link.advance(0.01)
    assert link.send_torque(0.1, 0.1) is False  # 60 ms
    assert "stale" in link.health().refusal and "60 ms" in link.health().refusal
    assert link.health().torque_refused == 1


def test_non_finite_torque_goes_out_as_zero() -> None:
    link = make()
    link.advance(0.01)
    link.arm()
    drive(link, 0.05)
    assert link.send_torque(math.nan, math.inf) is True
    link.advance(0.005)
    assert link.plant.torque == Torques(0.0, 0.0)
    assert link.health().board_state is BoardState.ARMED  # not a board fault


def test_stop_zeroes_and_disarms_and_is_idempotent() -> None:
    link = make()
    link.advance(0.01)
    link.arm()
    drive(link, 0.05)
    for _ in range(3):
        link.stop()
        link.advance(0.01)
    assert link.plant.torque == Torques(0.0, 0.0)
    assert link.health().board_state is BoardState.DISARMED
    assert link.send_torque(0.1, 0.1) is False


def test_board_limit_applies_in_the_sim() -> None:
    link = make(board=BoardConfig(torque_limit_nm=0.5))
    link.advance(0.01)
    link.arm()
    drive(link, 0.02, tau=(3.0, -3.0))
    assert link.plant.torque == Torques(0.5, -0.5)


def test_rtt_in_sim_is_at_most_one_telemetry_period() -> None:
    link = make()
    link.advance(0.01)
    link.arm()
    drive(link, 0.5, dt_s=0.003)  # commands out of phase with the 5 ms telemetry
    h = link.health()
    assert 0.0 <= h.rtt_p50_s <= h.rtt_p99_s <= 0.005 + 1e-9
    assert h.lost_frames == 0 and h.bad_frames == 0


def test_host_counts_a_board_restart_after_it_cleared_the_reset_bit() -> None:
    from wmrtrack.drivers.protocol import TelemetryMsg

    link = make()
    link.advance(0.01)
    assert link.health().faults & FaultBits.RESET and link.health().board_resets == 0
    link.clear_fault()
    link.advance(0.02)
    assert not link.health().faults & FaultBits.RESET
    link.arm()
    link.advance(0.02)
    assert link.health().armed
    # a board that restarts: its next report carries RESET again
    t = link.host.board_telemetry()
    link.host._on_telemetry(
        TelemetryMsg(
            t.board_time_us + 5000, 0.0, 0.0, 0.0, 0.0, 0, int(FaultBits.RESET), t.last_seq, 0
        ),
        0.0,
    )
    h = link.health()
    assert h.board_resets == 1 and not h.armed and "restarted" in h.refusal
