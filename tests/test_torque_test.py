"""`wmrtrack link-check --torque-test NM`: the first wiring check, against the Python board
and against the firmware in QEMU, rightly wired and with the right motor wired backwards
(hw=sim built with WMR_SIM_RIGHT_MOTOR_SIGN=-1: firmware/build/sim-right-backwards.elf)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator

import pytest
from firmware_build import require_firmware

from wmrtrack.control.types import Pose
from wmrtrack.drivers.sim.board_server import BoardServer
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.sim.qemu_board import QemuBoard


def link_check(port: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", "link-check", "--port", port, *extra],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture(params=["python", "firmware"])
def port(request) -> Iterator[str]:
    if request.param == "python":
        with BoardServer(RobotPlant(PlantConfig(), Pose(0.0, 0.0, 0.0))) as srv:
            yield srv.path
    else:
        with QemuBoard(require_firmware() / "sim.elf") as q:
            yield q.link_path


def test_a_rightly_wired_robot_passes_and_ends_disarmed(port: str) -> None:
    # heartbeats at 50 Hz while measuring: QEMU's USART takes 3-30 KB/s on a busy machine
    res = link_check(port, "--seconds", "0.3", "--rate-hz", "50", "--torque-test", "0.2")
    assert res.returncode == 0, res.stdout + res.stderr
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("torque test")]
    assert len(lines) == 3 and all("ok" in ln for ln in lines)
    # and a second check finds the board disarmed, with no fault left by the first
    again = link_check(port, "--seconds", "0.2")
    assert again.returncode == 0 and "board       DISARMED, faults none" in again.stdout


def test_the_right_motor_wired_backwards_is_exit_5_naming_the_wheel() -> None:
    with QemuBoard(require_firmware() / "sim-right-backwards.elf") as q:
        res = link_check(q.link_path, "--seconds", "0.2", "--rate-hz", "50", "--torque-test", "0.2")
    assert res.returncode == 5, res.stdout + res.stderr
    assert "right wheel wrong sign" in res.stderr and "left wheel" not in res.stderr
    assert res.stderr.count("\n") == 1  # one line, no traceback


def test_out_of_range_torque_is_a_one_line_usage_error() -> None:
    res = link_check("/dev/null", "--torque-test", "12")
    assert res.returncode == 2 and "Traceback" not in res.stderr
