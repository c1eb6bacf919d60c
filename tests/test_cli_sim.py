"""`wmrtrack sim` from the command line: outputs, and one-line errors for bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.runlog import read_run_log

SUMMARY_KEYS = {
    "mode",
    "scenario",
    "camera",
    "sim_time_s",
    "wall_s",
    "realtime_factor",
    "settle_s",
    "errors_after_settle",
    "e3_steady_on_arc_deg",
    "cross_track_rms_mm",
    "v_max_mps",
    "omega_max_radps",
    "tau_max_nm",
    "stop_reason",
}
PLOTS = {
    "fig4_errors.png",
    "fig5_wheel_speeds.png",
    "fig6_linear_velocity.png",
    "fig7_angular_velocity.png",
    "fig8_torques.png",
    "fig9_xy.png",
}


def _wmrtrack(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_sim_writes_summary_log_plots_and_recording(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _wmrtrack("sim", "--camera", "none", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "rerun " in proc.stdout and "recording.rrd" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["mode"] == "sim" and summary["scenario"] == "paper"
    assert summary["stop_reason"] == "path_end"
    assert set(summary["errors_after_settle"]) == {
        "e1_rms_mm",
        "e2_rms_mm",
        "e3_rms_deg",
        "e1_max_mm",
        "e2_max_mm",
        "e3_max_deg",
    }
    cols = read_run_log(out / "log.csv")
    assert len(cols["t_s"]) > 1000 and cols["t_s"][-1] == pytest.approx(
        summary["sim_time_s"], abs=0.01
    )
    assert {p.name for p in (out / "plots").iterdir()} == PLOTS
    assert all((out / "plots" / p).stat().st_size > 10_000 for p in PLOTS)
    rrd = out / "recording.rrd"
    assert rrd.stat().st_size > 10_000
    verify = subprocess.run(
        [str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert verify.returncode == 0, verify.stderr


def test_seconds_cuts_the_run(tmp_path: Path) -> None:
    assert main(["sim", "--out", str(tmp_path), "--seconds", "2", "--quiet", "--no-plots"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sim_time_s"] == pytest.approx(2.0, abs=0.01)
    assert summary["stop_reason"] == "duration"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "no-such-scenario"], "unknown scenario"),
        (["--scenario", "missing.toml"], "scenario file not found"),
        (["--set", "gains.k9=1"], "unknown key 'k9'"),
        (["--set", "gains.k1=-1"], "gains.k1 = -1.0 is out of range (0, 1000] 1/s"),
        (["--set", "gains.k1=fast"], "gains.k1: expected float"),
        (["--seconds", "-3"], "argument --seconds: -3 is out of range (0, 3600] s"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    proc = _wmrtrack("sim", "--out", str(tmp_path / "o"), "--quiet", *args)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[gains\nk1 = 1", "not valid TOML"),
        ("[nonsense]\nx = 1\n", "unknown key 'nonsense'"),
        ("[rates]\ncamera_hz = 0.0\n", "rates.camera_hz = 0.0 is out of range [1, 1000] Hz"),
    ],
)
def test_malformed_config_file(tmp_path: Path, content: str, message: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(content)
    proc = _wmrtrack("sim", "--out", str(tmp_path / "o"), "--quiet", "--config", str(cfg))
    assert proc.returncode == 2 and message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_malformed_scenario_file(tmp_path: Path) -> None:
    sc = tmp_path / "bad.toml"
    sc.write_text(
        'name = "x"\n[path]\nstart_xy_m = [0, 0]\nsegments = [{ spiral = 1 }]\n'
        "[robot_start]\npoint_xy_m = [0, 0]\n"
    )
    proc = _wmrtrack("sim", "--out", str(tmp_path / "o"), "--quiet", "--scenario", str(sc))
    assert proc.returncode == 2 and "unknown segment keys" in proc.stderr


def test_viewer_that_cannot_open_costs_only_a_warning(tmp_path: Path) -> None:
    """--viewer with no display: the viewer process dies; the run and its recording go on."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "wmrtrack.app.cli",
            "sim",
            "--camera",
            "none",
            "--seconds",
            "0.5",
            "--viewer",
            "--quiet",
            "--no-plots",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0
    assert "Traceback" not in proc.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["sim_time_s"] >= 0.5
    assert (tmp_path / "recording.rrd").stat().st_size > 1000


def test_sim_exits_5_on_a_safety_stop(tmp_path: Path) -> None:
    """Scripts, sweeps and benchmarks see a run that did not finish: exit 5, like `run`."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "wmrtrack.app.cli",
            "sim",
            *("--camera", "none", "--seconds", "2", "--quiet", "--no-plots"),
            # telemetry every 5 ms can never be fresher than 1 ms: a safety stop at once
            *("--out", str(tmp_path), "--set", "safety.telemetry_stale_s=0.001"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "telemetry_stale"
    assert proc.returncode == 5, proc.stderr
    assert "safety stop: telemetry_stale" in proc.stderr
