"""`wmrtrack identify` and the excitation run (issue 15): recovery of a plant that differs
from the controller's model, and one-line refusals.

The recovery test runs a short (20 s) excitation with the true pose plus vision-sized
noise instead of the rendered camera (so it takes seconds), recorded in the recording
format, and checks the issue's bounds; the full-length run through the synthetic camera is
benchmarks/bench_identify.py.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.config import load_config, with_assumed_latency
from wmrtrack.app.loop import PoseMeasurement
from wmrtrack.app.recording import RecordingWriter
from wmrtrack.app.runlog import RunLogWriter, read_run_log
from wmrtrack.app.sim.loop import noisy_truth, run_sim
from wmrtrack.app.sim.plant_file import load_plant
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.excitation import Excitation
from wmrtrack.control.types import Pose
from wmrtrack.drivers.interfaces import Frame

PLANT = Path(__file__).parent / "data" / "plant-issue15.toml"
# the noise of vision on the synthetic camera (measured: 0.2 mm RMS misfit per stretch of
# the geometry fit, 1.1 mrad per frame of the latency fit, on a 30 s excitation run)
NOISE = ["sim.pose_noise_m=0.00015", "sim.heading_noise_rad=0.0008", "sim.seed=0"]


def _record(folder: Path, overrides: list[str], excitation: Excitation, plant: Path | None):
    """An excitation run on simulated time, recorded as `--record` does (tiny images)."""
    cfg = with_assumed_latency(load_config(overrides=overrides), simulated=True)
    truth = load_plant(plant, cfg) if plant else None
    rec = RecordingWriter(folder, "png", block_when_full=True)
    rec.write_json("config", cfg)
    log = RunLogWriter(rec.log_path)
    inner = noisy_truth(cfg, np.random.default_rng(cfg.sim.seed))
    image = np.zeros((16, 16, 3), np.uint8)
    count = [0]

    def measure(plant_, t_s: float, t_believed_s: float) -> PoseMeasurement:
        meas = inner(plant_, t_s, t_believed_s)
        p = meas.pose  # plain floats, as vision gives them (the noise is numpy's)
        if truth is not None and truth.marker is not None:
            # vision with the configured mount on a marker mounted elsewhere: P_o off by
            # R(φ)·Δoffset, the heading by Δyaw
            da = truth.marker.offset_m[0] - cfg.marker.offset_m[0]
            dl = truth.marker.offset_m[1] - cfg.marker.offset_m[1]
            c, s_ = math.cos(p.heading_rad), math.sin(p.heading_rad)
            p = Pose(
                p.x_m + c * da - s_ * dl,
                p.y_m + s_ * da + c * dl,
                p.heading_rad + truth.marker.yaw_rad - cfg.marker.yaw_rad,
            )
        meas = PoseMeasurement(
            Pose(float(p.x_m), float(p.y_m), float(p.heading_rad)), meas.t_capture_s
        )
        arrival = t_believed_s + cfg.camera.latency_s
        rec.write_frame(Frame(image=image, t_s=t_believed_s, index=count[0]), arrival, meas.pose)
        count[0] += 1
        return meas

    try:
        result = run_sim(
            cfg,
            load_scenario("paper"),
            None,
            measure=measure,
            sink=log,
            truth=truth,
            excitation=excitation,
        )
    finally:
        log.close()
        rec.close()
    return result, truth


@pytest.fixture(scope="module")
def excited(tmp_path_factory) -> tuple[Path, object]:
    folder = tmp_path_factory.mktemp("identify") / "rec"
    result, truth = _record(folder, NOISE, Excitation(seconds=20.0), PLANT)
    assert result.stop_reason == "duration"
    return folder, truth


def test_identify_recovers_the_plant(excited, tmp_path: Path, capsys) -> None:
    folder, truth = excited
    out = tmp_path / "params.toml"
    assert main(["identify", str(folder), "--out", str(out), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "±" in printed and "residual" in printed and "ms" in printed
    cfg = load_config(out)  # the overlay is a --config file
    got, want = cfg.robot, truth.robot
    assert got.mass_kg == pytest.approx(want.mass_kg, rel=0.03)
    assert got.inertia_kgm2 == pytest.approx(want.inertia_kgm2, rel=0.03)
    assert got.radius_right_m == pytest.approx(want.radius_right_m, rel=0.003)
    assert got.radius_left_m == pytest.approx(want.radius_left_m, rel=0.003)
    assert got.half_axle_m == pytest.approx(want.half_axle_m, rel=0.005)
    for name in (
        "viscous_right_nmsprad",
        "viscous_left_nmsprad",
        "coulomb_right_nm",
        "coulomb_left_nm",
    ):
        assert getattr(got, name) == pytest.approx(getattr(want, name), rel=0.10), name
    assert cfg.camera.latency_s == pytest.approx(truth.camera_latency_s, abs=0.005)
    # the marker mount: within 1 mm and 5 mrad of where it really sits
    assert cfg.marker.offset_m == pytest.approx(truth.marker.offset_m, abs=0.001)
    assert cfg.marker.yaw_rad == pytest.approx(truth.marker.yaw_rad, abs=0.005)
    raw = tomllib.loads(out.read_text())
    assert set(raw) == {"robot", "marker", "camera"}


def test_identify_outputs_never_overwrite_files_of_the_users(excited, tmp_path: Path, capsys):
    """--out's plots folder is an output folder (refused when someone else's files are in
    it, replaced whole), and the overlay goes through a temporary of its own: a params.toml.tmp
    of the user's was overwritten before."""
    folder, _ = excited
    out = tmp_path / "params.toml"
    mine = tmp_path / "params.toml.tmp"
    mine.write_text("my notes\n")
    plots = tmp_path / "params-plots"
    plots.mkdir()
    (plots / "fig.png").write_text("my figure\n")
    assert main(["identify", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "params-plots" in err and "no earlier wmrtrack output" in err and "\n" not in err
    assert not out.exists() and (plots / "fig.png").read_text() == "my figure\n"
    (plots / "fig.png").unlink()
    for _ in range(2):  # the second run replaces the first's plots whole
        assert main(["identify", str(folder), "--out", str(out), "--quiet"]) == 0
    assert mine.read_text() == "my notes\n"
    assert (plots / "latency_alignment.png").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "params-plots",
        "params.toml",
        "params.toml.tmp",
    ]


def test_identify_refuses_a_camera_that_saw_no_motion(excited, tmp_path: Path, capsys) -> None:
    """Every frame at one pose: the time-shift fit's cost is flat and it raised a
    ValueError (a traceback); now one line saying there is too little excitation."""
    import csv
    import shutil

    folder, _ = excited
    copy = tmp_path / "rec"
    shutil.copytree(folder, copy)
    rows = list(csv.reader((copy / "frames.csv").open()))
    for name in ("x_m", "y_m", "heading_rad"):
        i = rows[0].index(name)
        for row in rows[1:]:
            row[i] = "0.1"
    with (copy / "frames.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    out = tmp_path / "p.toml"
    assert main(["identify", str(copy), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "too little excitation" in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_identify_refuses_a_recording_without_telemetry(excited, tmp_path: Path, capsys) -> None:
    import shutil

    folder, _ = excited
    copy = tmp_path / "rec"
    shutil.copytree(folder, copy)
    (copy / "log.csv").unlink()
    assert main(["identify", str(copy), "--out", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert "without telemetry" in err and err.count("\n") == 1


def test_identify_names_a_damaged_log_once(excited, tmp_path: Path, capsys) -> None:
    import shutil

    folder, _ = excited
    copy = tmp_path / "rec"
    shutil.copytree(folder, copy)
    (copy / "log.csv").write_text("")
    assert main(["identify", str(copy), "--out", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert f"error: {copy / 'log.csv'}: empty (no header)" in err  # the path once, not twice
    assert err.count("\n") == 1


def test_identify_refuses_too_little_excitation(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "rec"
    _record(folder, NOISE, Excitation(seconds=4.0, torque_nm=0.002), PLANT)
    assert main(["identify", str(folder), "--out", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert "too little excitation to identify" in err and err.count("\n") == 1


def test_leaving_the_radius_stops_the_run(tmp_path: Path) -> None:
    result, _ = _record(tmp_path / "rec", NOISE, Excitation(seconds=20.0, radius_m=0.05), None)
    assert result.stop_reason == "left_area"
    assert result.sim_time_s < 20.0


def test_plant_file_refuses_the_factor_keys(tmp_path: Path, capsys) -> None:
    code = main(
        [
            "sim",
            "--camera",
            "none",
            "--plant",
            str(PLANT),
            "--mass-factor",
            "0.8",
            "--seconds",
            "0.1",
            "--out",
            str(tmp_path / "o"),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "sim.mass_factor" in err and err.count("\n") == 1
    bad = tmp_path / "bad.toml"
    bad.write_text("[sim]\nseed = 3\n")
    code = main(
        [
            "sim",
            "--camera",
            "none",
            "--plant",
            str(bad),
            "--seconds",
            "0.1",
            "--out",
            str(tmp_path / "o"),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "sim.seed" in err and err.count("\n") == 1


# wall-time limits loosened: this test is about --excite's plumbing on a machine that may be
# busy with other tests; the safety stops themselves are tested in test_safety_pty.py
RELAXED = (
    "--set", "safety.telemetry_stale_s=0.3",
    "--set", "safety.command_lag_s=0.6",
    "--set", "safety.camera_stall_periods=15",
    "--set", "safety.marker_timeout_s=0.6",
)  # fmt: skip


def test_run_excite_against_the_emulated_board(tmp_path: Path) -> None:
    """`wmrtrack run --excite` end to end on wall time (synthetic camera, the emulated board
    on a pty): no path needed, the robot driven, the recording holds the excitation, the
    run ends after its time."""
    import json
    import os
    import subprocess
    import sys

    from wmrtrack.drivers.sim.board_server import BoardServer
    from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
    from wmrtrack.drivers.sim.pose_channel import PosePublisher

    cfg = load_config()
    plant = RobotPlant(PlantConfig(), load_scenario("paper").start_pose(cfg.robot.point_offset_m))
    sock = str(tmp_path / "pose.sock")
    pub = PosePublisher(sock)
    server = BoardServer(plant, on_advance=lambda t, p: pub.publish(t, p.pose, p.twist)).start()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "wmrtrack.app.cli", "run", "--camera", "synthetic",
             "--port", server.path, "--pose-socket", sock, "--excite", "--excite-seconds", "2",
             "--record", str(tmp_path / "rec"), "--set", "record.image_format=jpg",
             "--out", str(tmp_path / "out"), "--quiet",
             "--set", "synthetic.motion_blur=false", *RELAXED],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["stop_reason"] == "duration"
        excitation = json.loads((tmp_path / "rec" / "excitation.json").read_text())
        assert excitation["seconds"] == 2.0 and excitation["torque_nm"] == 0.3
        cols = read_run_log(tmp_path / "out" / "log.csv")
        excited = cols["phase"] == "tracking"
        # the multi-sine on the wheels: torques swinging by a good part of ±0.3 N·m
        assert np.ptp(cols["tau_r_nm"][excited] - cols["tau_l_nm"][excited]) > 0.1
    finally:
        server.stop()
        pub.close()
        if os.path.exists(sock):
            os.unlink(sock)
