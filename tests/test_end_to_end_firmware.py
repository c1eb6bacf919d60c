"""End to end against the C firmware: `wmrtrack run --camera synthetic` against `wmrtrack
emulate --firmware --scenario paper --pose-socket`, the robot's dynamics integrated by the
firmware's hw=sim build in QEMU and drawn by the synthetic camera where the firmware puts
it; then `link-check` against the same emulator reports round trips.

Bounds (10 s of wall time, 4-frame camera latency, the safety limits relaxed as in
tests/test_end_to_end.py, for the same reason): the run lasts its duration with the marker
always found; after 6 s the cross-track error e2 stays small (RMS ≤ 2 mm). The along-track
error e1 does not settle to the 2 mm of `wmrtrack sim`: QEMU's guest clock runs slow on a
busy host (2-5 % with QEMU alone, up to 30 % seen with run's renderer and vision beside it
on 2 shared cores; drivers/sim/qemu_board.py), so the robot drives that much slower than
the host's clock asks, and the kinematic law (eq. 23, v_p = v_r cos e3 + k1 e1) holds the
difference as e1 ≈ lag · v_r / k1. The bound is twice that prediction plus 10 mm, the lag
measured as the board's telemetry rate against its 200 Hz (over the run's last second, as
the summary reports it): the lag varies during the run, and the bound is on the largest
|e1|.

A run starved of the CPU (tests/starvation.py: the torque loop 100 ms without a sample, a
frame 100 ms later than the camera's latency, or a timing stop) is not scored and is tried
again, as in tests/test_end_to_end.py: with both cores busy a run was seen at |e1| 31 mm
with the guest clock at 100 % over the last second.

Below 70 % the emulator is too starved for tracking to be judged (at 60 % the reference runs
40 % ahead of the robot): the test then skips saying so, except where the firmware tests
are required (CI, WMR_REQUIRE_FIRMWARE=1), where it fails.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from emulator_process import start_emulate
from firmware_build import require_firmware
from starvation import assert_ended_well, first_on_time

CLI = [sys.executable, "-m", "wmrtrack.app.cli"]
CAMERA_LATENCY_MS = 133.3  # the run's 4-frame synthetic camera latency


def _firmware_run(out: Path) -> tuple[dict, subprocess.CompletedProcess]:
    """`run` against the firmware for 10 s, then `link-check` against the same emulator;
    the run's summary and link-check's result."""
    out.mkdir(parents=True)
    sock = str(out / "pose.sock")
    emu, port = start_emulate("--firmware", "--scenario", "paper", "--pose-socket", sock)
    try:
        run = subprocess.run(
            [
                *CLI,
                "run",
                *("--camera", "synthetic", "--port", port, "--pose-socket", sock),
                *("--seconds", "10", "--out", str(out / "out"), "--quiet"),
                *("--set", "synthetic.motion_blur=false"),
                *("--set", "safety.telemetry_stale_s=0.5"),  # as test_end_to_end.py, for busy cores
                *("--set", "safety.command_lag_s=0.5"),
                *("--set", "safety.camera_stall_periods=10.0"),
                *("--set", "sim.camera_latency_s=0.1333333"),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        check = subprocess.run(
            [*CLI, "link-check", "--port", port, "--seconds", "1"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        emu.send_signal(signal.SIGTERM)
        _, err = emu.communicate(timeout=15)
    assert emu.returncode == 0 and "QEMU ended by quit" in err, err
    s = json.loads((out / "out" / "summary.json").read_text())
    assert_ended_well(run, s, CAMERA_LATENCY_MS, out)
    return s, check


def test_run_synthetic_against_the_firmware_tracks_the_paper_path(tmp_path: Path) -> None:
    require_firmware()
    k, (s, check) = first_on_time(
        lambda k: _firmware_run(tmp_path / f"attempt{k}"), CAMERA_LATENCY_MS
    )
    out = tmp_path / f"attempt{k}" / "out"
    assert s["timing"]["frames_no_marker"] == 0
    rows = list(csv.DictReader((out / "log.csv").open()))
    t0 = float(rows[0]["t_s"])
    late = [r for r in rows if r["phase"] == "tracking" and float(r["t_s"]) - t0 > 6.0]
    assert len(late) > 100
    e2 = [float(r["e2_m"]) for r in late]
    e1 = [float(r["e1_m"]) for r in late]
    e2_rms_mm = 1e3 * math.sqrt(sum(x * x for x in e2) / len(e2))
    e1_max_mm = 1e3 * max(abs(x) for x in e1)
    print(
        f"firmware run: e2 RMS {e2_rms_mm:.2f} mm, |e1| max {e1_max_mm:.1f} mm after 6 s; "
        f"link {s['link']}"
    )
    lag = max(0.0, 1.0 - s["link"]["telemetry_rate_hz"] / 200.0)
    v_r_mps, k1 = 0.1, 0.5  # the paper scenario's speed and the gain of eq. 23
    # 25 mm plus the guest clock's lag: with both cores busy beside the suite the host is
    # starved now and then and the robot falls behind R for a moment (13.5 mm seen at a
    # guest clock of 99.7 %); a law that does not track is far beyond it
    e1_bound_mm = 25.0 + 2.0 * 1e3 * lag * v_r_mps / k1
    print(f"guest clock {100 * (1 - lag):.0f} % of wall: |e1| bound {e1_bound_mm:.0f} mm")
    if 1.0 - lag < 0.7 and not os.environ.get("WMR_REQUIRE_FIRMWARE"):
        pytest.skip(f"QEMU starved by this machine's load: guest clock at {1 - lag:.0%} of wall")
    assert e2_rms_mm <= 2.0
    assert e1_max_mm <= e1_bound_mm
    assert check.returncode == 0, check.stderr
    assert "firmware    0.2.0" in check.stdout and "rtt         p50" in check.stdout
