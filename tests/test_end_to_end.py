"""End to end with no hardware: `wmrtrack run --camera synthetic` against `wmrtrack emulate
--pty`, two processes talking the STM32 protocol over a pseudo-terminal, for 10 s of wall
time on the paper scenario, held to the same accuracy bounds as the simulation."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path


def test_run_synthetic_against_the_emulator_follows_the_paper_path(tmp_path: Path) -> None:
    sock = str(tmp_path / "pose.sock")
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wmrtrack.app.cli",
            "emulate",
            "--pty",
            "--scenario",
            "paper",
            "--pose-socket",
            sock,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = emu.stdout.readline().strip()
        assert port.startswith("/dev/"), emu.stderr.read()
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
                str(tmp_path / "out"),
                "--quiet",
                # Three processes share two cores here, and a process starved for 50 ms is a
                # safety stop by design. This test is about tracking accuracy across the
                # process boundary; the 50 ms / 3-frame limits have their own tests
                # (test_safety_pty.py, test_link_pty.py), so here they are relaxed, and the
                # renderer's motion blur (~14 ms a frame, bench_renderer) is left off.
                "--set",
                "synthetic.motion_blur=false",
                "--set",
                "safety.telemetry_stale_s=0.25",
                "--set",
                "safety.camera_stall_periods=10.0",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert run.returncode == 0, run.stderr
        s = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert s["stop_reason"] == "duration"
        assert s["scored_on"] == "true pose"
        assert s["settle_s"] is not None and s["settle_s"] <= 6.0
        assert s["cross_track_rms_mm"] <= 2.0
        assert s["timing"]["frames_no_marker"] == 0
    finally:
        emu.send_signal(signal.SIGTERM)
        emu.wait(timeout=10)
