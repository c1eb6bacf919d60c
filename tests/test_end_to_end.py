"""End to end with no hardware: `wmrtrack run --camera synthetic` against `wmrtrack emulate
--pty`, two processes talking the STM32 protocol over a pseudo-terminal, for 10 s of wall
time on the paper scenario with a 4-frame (133 ms) camera latency: it must track as well as
`wmrtrack sim` does at the same latency and seed, and its recording must pass its own
`replay --check`."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from emulator_process import start_emulate
from starvation import assert_ended_well, first_on_time

LATENCY = ("--set", "sim.camera_latency_s=0.1333333")  # 4 frames, for run's synthetic camera


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


CAMERA_LATENCY_MS = 133.3


def _live_run(out: Path) -> dict:
    """`run --camera synthetic` against `emulate --pty` for 10 s; its summary."""
    out.mkdir(parents=True)
    sock = str(out / "pose.sock")
    # the board's watchdog as relaxed as the run's telemetry limit below; it has its own tests
    emu, port = start_emulate(
        "--pty", "--scenario", "paper", "--pose-socket", sock, "--watchdog-ms", "500"
    )
    try:
        run = subprocess.run(
            [
                sys.executable,
                "-m",
                "wmrtrack.app.cli",
                "run",
                "--camera",
                "synthetic",
                "--port",
                port,
                "--pose-socket",
                sock,
                "--seconds",
                "10",
                "--out",
                str(out / "out"),
                "--quiet",
                # Three processes share two cores here, and a process starved for 50 ms is a
                # safety stop by design. This test is about tracking accuracy across the
                # process boundary; the 50 ms / 3-frame limits have their own tests
                # (test_safety_pty.py, test_link_pty.py), so here they are relaxed, and the
                # renderer's motion blur (~14 ms a frame, bench_renderer) is left off.
                "--set",
                "synthetic.motion_blur=false",
                "--set",
                "safety.telemetry_stale_s=0.5",
                "--set",
                "safety.command_lag_s=0.5",
                "--set",
                "safety.camera_stall_periods=10.0",
                *LATENCY,
                # recorded as jpg: png encoding would compete for the two cores
                *("--record", str(out / "rec"), "--set", "record.image_format=jpg"),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        emu.send_signal(signal.SIGTERM)
        _, emu_err = emu.communicate(timeout=30)
    # however the run went, the board ended disarmed or faulted: no torque (the emulator's
    # last words)
    state = re.search(r"emulate: stopped; state (\w+)", emu_err)
    assert state and state[1] in ("DISARMED", "FAULT"), emu_err
    s = json.loads((out / "out" / "summary.json").read_text())
    assert_ended_well(run, s, CAMERA_LATENCY_MS, out)
    return s


def test_run_synthetic_against_the_emulator_follows_the_paper_path(tmp_path: Path) -> None:
    k, s = first_on_time(lambda k: _live_run(tmp_path / f"attempt{k}"), CAMERA_LATENCY_MS)
    out = tmp_path / f"attempt{k}"
    assert s["scored_on"] == "true pose"
    assert s["settle_s"] is not None and s["settle_s"] <= 6.0
    assert s["cross_track_rms_mm"] <= 2.0
    assert s["timing"]["frames_no_marker"] == 0
    lat = s["latency_ms"]
    assert lat["exposure_to_grab"]["p50"] == pytest.approx(133.3, abs=10.0)
    assert lat["total"]["p50"] >= lat["exposure_to_grab"]["p50"]
    # the simulation of the same set-up (motion blur off like the run's camera)
    sim = _cli(
        "sim",
        "--seconds",
        "10",
        "--latency-frames",
        "4",
        "--set",
        "synthetic.motion_blur=false",
        "--out",
        str(tmp_path / "sim"),
        "--quiet",
        "--no-plots",
    )
    assert sim.returncode == 0, sim.stderr
    s_sim = json.loads((tmp_path / "sim" / "summary.json").read_text())
    # as well as the simulation, give or take the wall clock's own jitter: with the heading
    # lag (issue 17) the sim's RMS fell to ~0.24 mm, where a live run's scheduling (0.3-0.5 mm
    # seen) is no longer small beside it
    assert s["cross_track_rms_mm"] <= 1.5 * s_sim["cross_track_rms_mm"] + 0.3
    # a recording of a live run replays to the same commands, images dropped by the
    # recorder or not (frames.csv keeps every processed frame's pose)
    check = _cli(
        "replay", str(out / "rec"), "--out", str(out / "re"), "--check", "--no-plots", "--quiet"
    )
    # what a failure needs to be understood: the divergence, the run's timing, the drops
    assert check.returncode == 0, (check.stderr, s["timing"], s.get("recording"), str(out))
