"""The real host driver (pyserial, reader thread) against the emulated board on a real pty.

Wall-clock tests: each runs for well under a second or two. Time limits from the issue are
asserted as stated; where two threads' scheduling adds to them the allowance is named.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import pytest
from watchdog_timing import STATE_WAIT_S, assert_watchdog_timing, run_torque

from wmrtrack.control.types import Pose
from wmrtrack.drivers.protocol import BoardState, FaultBits
from wmrtrack.drivers.serial_link import LinkUnavailable, SerialLink
from wmrtrack.drivers.sim.board_server import BoardServer
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant

TELEMETRY_PERIOD_S = 1.0 / 200.0
SCHED_ALLOWANCE_S = 0.01  # [s] board thread, reader thread and test thread share two cores


@pytest.fixture
def server(tmp_path) -> Iterator[BoardServer]:
    plant = RobotPlant(PlantConfig(), Pose(0.0, 0.0, 0.0))
    # a stable name in front of the pty, as /dev/serial/by-id/ gives a real adapter
    link_path = str(tmp_path / "usb-wmrtrack_emulated_board-if00")
    with BoardServer(plant, link_path=link_path) as srv:
        yield srv


@pytest.fixture
def link(server: BoardServer) -> Iterator[SerialLink]:
    with SerialLink(server.path) as lk:
        lk.hello()
        yield lk


def armed(link: SerialLink) -> bool:
    return link.wait_for(lambda: link.health().armed, STATE_WAIT_S)


def test_by_id_style_symlink_is_accepted_and_resolved(server, link) -> None:
    assert os.path.islink(server.path)
    assert link.resolved_port == server.device_path
    assert link.host.versions is not None and link.host.versions.protocol_version == 1


def test_port_is_opened_exclusively(server, link) -> None:
    with pytest.raises(LinkUnavailable):
        SerialLink(server.path).open()


def test_watchdog_zeroes_torque_within_100ms_plus_one_telemetry_period(link) -> None:
    # on the board's clock, best of three (tests/watchdog_timing.py)
    assert_watchdog_timing(link, 0.0, "python board")


def test_rearming_needs_clear_fault_then_arm(server, link) -> None:
    link.arm()
    assert armed(link)
    run_torque(link, 0.05)
    assert link.wait_for(lambda: link.health().board_state is BoardState.FAULT, 1.0)
    link.arm()  # arm alone after a fault: refused by the board
    assert link.wait_for(lambda: "FAULT_LATCHED" in link.health().refusal, STATE_WAIT_S)
    assert link.send_torque(0.2, 0.2) is False
    assert server.board.state is BoardState.FAULT
    link.clear_fault()
    assert link.wait_for(lambda: link.health().board_state is BoardState.DISARMED, STATE_WAIT_S)
    assert link.send_torque(0.2, 0.2) is False  # cleared is not armed
    link.arm()
    assert armed(link)
    run_torque(link, 0.05, tau=0.3)
    assert server.board.tau.right_nm == pytest.approx(0.3, rel=1e-6)


def test_unplug_is_noticed_within_half_a_second_and_reconnect_comes_back_disarmed(
    server, link
) -> None:
    link.arm()
    assert armed(link)
    run_torque(link, 0.1)
    t_unplug = time.monotonic()
    server.unplug()
    assert link.wait_for(lambda: not link.health().connected, 0.5)
    noticed_s = time.monotonic() - t_unplug
    assert noticed_s <= 0.5
    assert link.send_torque(0.2, 0.2) is False
    assert "not connected" in link.health().refusal
    time.sleep(0.2)
    server.replug()
    assert link.wait_for(lambda: link.health().connected, 1.0)
    assert link.wait_for(lambda: link.health().telemetry_age_s is not None, 1.0)
    h = link.health()
    assert h.reconnects == 1 and not h.armed
    assert h.board_state is not BoardState.ARMED
    assert link.send_torque(0.2, 0.2) is False  # arming never survives a reconnect


def test_stale_telemetry_stops_torque(server, link) -> None:
    link.arm()
    assert armed(link)
    run_torque(link, 0.05)
    server.tx_muted = True  # the board's replies stop arriving; the port stays up
    t_mute = time.monotonic()
    sent, refused_at, why = [], None, ""
    while time.monotonic() < t_mute + 0.15:
        # the gate decides after this instant, so its telemetry was at least this old: the
        # promise holds exactly, with no allowance for the write that follows the decision
        t_asked = time.monotonic()
        if link.send_torque(0.1, 0.1):
            sent.append(t_asked)
        elif refused_at is None:
            refused_at, why = time.monotonic(), link.health().refusal
        time.sleep(0.002)
    last_report = link.telemetry().received_t_s
    assert refused_at is not None and "stale" in why
    assert max(sent) - last_report <= 0.05  # nothing was sent on telemetry older than 50 ms
    # the refusal returned after the limit: the gate did not refuse fresh telemetry
    assert refused_at - last_report > 0.05
    # with no torque coming, the board's own watchdog does its part
    time.sleep(0.15)
    assert server.board.state is BoardState.FAULT
    assert server.board.faults == FaultBits.WATCHDOG | FaultBits.RESET
