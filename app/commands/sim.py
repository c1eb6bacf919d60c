"""`wmrtrack sim`: the whole loop in simulation, writing summary, log, plots and recording."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from wmrtrack.app import report
from wmrtrack.app.config import (
    RANGES,
    Range,
    add_config_arguments,
    add_controller_argument,
    assumed_latency_s,
    controller_overrides,
    load_config,
    ranged,
    viewer_url,
    with_assumed_latency,
)
from wmrtrack.app.errors import EXIT_SAFETY_STOP, UserError
from wmrtrack.app.excite import add_excite_arguments, excitation_from_args
from wmrtrack.app.loop import SAFETY_STOPS
from wmrtrack.app.outputs import OutputFolder
from wmrtrack.app.runlog import RunLogWriter, TeeLog, read_run_log
from wmrtrack.app.sim.loop import CONTINUOUS, SimResult, run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary, latency_summary

CAMERAS = ("synthetic", "none")
# option ranges: the config's for the same quantity, in the option's unit
SECONDS_RANGE = Range(0.0, 3600.0, "s", open_lo=True)
POSE_NOISE_MM_RANGE = Range(0.0, 1000.0 * RANGES["sim.pose_noise_m"].hi, "mm")
HEADING_NOISE_DEG_RANGE = Range(0.0, 180.0, "deg")
LATENCY_MS_RANGE = Range(0.0, 1000.0 * RANGES["sim.camera_latency_s"].hi, "ms")
LATENCY_FRAMES_RANGE = Range(0, 30, "frames")
JITTER_MS_RANGE = Range(0.0, 1000.0 * RANGES["sim.frame_jitter_s"].hi, "ms")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the loop in simulation (no hardware)")
    p.add_argument("--scenario", default="paper", help="built-in name or a scenario TOML file")
    p.add_argument(
        "--camera",
        default="synthetic",
        choices=CAMERAS,
        help="synthetic: rendered frames through vision (default); "
        "none: the controller reads the true pose (plus --pose-noise)",
    )
    p.add_argument("--out", type=Path, default=Path("out/sim"), help="output folder")
    add_config_arguments(p)
    add_controller_argument(p)
    p.add_argument(
        "--seconds",
        type=ranged(SECONDS_RANGE),
        help=f"simulated duration {SECONDS_RANGE} (default: the scenario's)",
    )
    p.add_argument(
        "--seed", type=ranged(RANGES["sim.seed"], int), help="random seed (default: sim.seed)"
    )
    p.add_argument(
        "--continuous",
        action="store_true",
        help="idealised run: both laws and the pose at 1 kHz (the paper's setting)",
    )
    latency = p.add_mutually_exclusive_group()
    latency.add_argument(
        "--latency-frames",
        type=ranged(LATENCY_FRAMES_RANGE, int),
        help=f"the simulated camera's latency in frame periods, {LATENCY_FRAMES_RANGE} "
        "(sets sim.camera_latency_s)",
    )
    latency.add_argument(
        "--latency-ms",
        type=ranged(LATENCY_MS_RANGE),
        help=f"the simulated camera's latency, {LATENCY_MS_RANGE} (sets sim.camera_latency_s)",
    )
    p.add_argument(
        "--frame-jitter-ms",
        type=ranged(JITTER_MS_RANGE),
        help=f"± uniform jitter of that latency, {JITTER_MS_RANGE} (sim.frame_jitter_s)",
    )
    p.add_argument(
        "--frame-drop",
        type=ranged(RANGES["sim.frame_drop"]),
        help=f"probability that a frame never arrives, {RANGES['sim.frame_drop']}",
    )
    p.add_argument(
        "--pose-noise-mm",
        type=ranged(POSE_NOISE_MM_RANGE),
        help=f"pose noise std-dev, {POSE_NOISE_MM_RANGE}",
    )
    p.add_argument(
        "--heading-noise-deg",
        type=ranged(HEADING_NOISE_DEG_RANGE),
        help=f"heading noise std-dev, {HEADING_NOISE_DEG_RANGE}",
    )
    p.add_argument(
        "--mass-factor",
        type=ranged(RANGES["sim.mass_factor"]),
        help=f"plant mass / model mass, {RANGES['sim.mass_factor']}",
    )
    p.add_argument(
        "--inertia-factor",
        type=ranged(RANGES["sim.inertia_factor"]),
        help=f"plant inertia / model inertia, {RANGES['sim.inertia_factor']}",
    )
    p.add_argument(
        "--plant",
        type=Path,
        metavar="FILE",
        help="TOML of the simulated robot's true values ([robot], sim.camera_latency_s); "
        "the controller keeps its config",
    )
    add_excite_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="skip plots/ (faster)")
    p.add_argument(
        "--record",
        type=Path,
        metavar="DIR",
        help="record frames, log, config and calibration for `wmrtrack replay`",
    )
    p.add_argument("--viewer", action="store_true", help="also stream to a spawned rerun viewer")
    p.add_argument(
        "--connect", metavar="URL", type=viewer_url, help="also stream to a running rerun viewer"
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _load(args: argparse.Namespace):
    """The config with the options applied; --latency-frames counts the configured frames."""
    cfg = load_config(args.config, _overrides(args))
    if args.latency_frames is not None:
        latency_s = args.latency_frames / cfg.rates.camera_hz
        cfg = load_config(args.config, [*_overrides(args), f"sim.camera_latency_s={latency_s!r}"])
    return cfg


def _overrides(args: argparse.Namespace) -> list[str]:
    o = [*controller_overrides(args), *args.overrides]
    if args.seed is not None:
        o.append(f"sim.seed={args.seed}")
    if args.continuous:
        o += list(CONTINUOUS)
    if args.latency_ms is not None:
        o.append(f"sim.camera_latency_s={args.latency_ms / 1e3!r}")
    if args.frame_jitter_ms is not None:
        o.append(f"sim.frame_jitter_s={args.frame_jitter_ms / 1e3!r}")
    if args.frame_drop is not None:
        o.append(f"sim.frame_drop={args.frame_drop!r}")
    if args.pose_noise_mm is not None:
        o.append(f"sim.pose_noise_m={args.pose_noise_mm / 1e3!r}")
    if args.heading_noise_deg is not None:
        o.append(f"sim.heading_noise_rad={math.radians(args.heading_noise_deg)!r}")
    if args.mass_factor is not None:
        o.append(f"sim.mass_factor={float(args.mass_factor)!r}")
    if args.inertia_factor is not None:
        o.append(f"sim.inertia_factor={float(args.inertia_factor)!r}")
    return o


def _vision_setup(cfg, scenario, rec, stream, out: Path, recorder=None, marker=None):
    """Camera model, scene, perception; the path found in the survey frame; the hook.
    ``marker``: where the marker really sits (a plant file's), drawn there by the renderer
    while vision assumes the configured mount."""
    import cv2

    from wmrtrack.app.camera_view import CameraView
    from wmrtrack.app.perception import Perception
    from wmrtrack.app.sim.camera import (
        detect_start,
        synthetic_camera_model,
        synthetic_scene,
        vision_measure,
    )
    from wmrtrack.control.reference import reference_at

    # A sim's images are drawn and searched in small windows, where OpenCV's thread pool
    # costs more than it gives (measured: 8.3 s of CPU for 6.9 s of wall with its default
    # two threads, 6.3 s for 6.2 s with one), and a sweep runs one sim per core anyway.
    cv2.setNumThreads(1)
    camera = synthetic_camera_model(cfg)
    drawn = cfg if marker is None else dataclasses.replace(cfg, marker=marker)
    scene = synthetic_scene(drawn, camera, scenario.path.points_m)
    perception = Perception(camera, cfg)
    start = detect_start(cfg, scenario, camera, scene, perception)
    latency_s = assumed_latency_s(cfg, simulated=True)  # frame.t_s + this = its arrival
    if recorder is not None:
        from wmrtrack.app.session import record_setup

        record_setup(recorder, cfg, camera, start.survey, 0.0, start.near_xy_m)
    # the simulated loop starts at t = 0, so R at time t is reference_at(..., t)
    view = CameraView(
        rec,
        camera,
        cfg,
        start.line.points_m,
        lambda t: reference_at(start.path, cfg.reference, t),
        stream,
        start.line.others_m,
    )

    def on_frame(frame, result) -> None:
        if recorder is not None:
            meas = result.measurement
            recorder.write_frame(frame, frame.t_s + latency_s, None if meas is None else meas.pose)
        view(frame, result)

    from wmrtrack.app.vision_log import PATH_CSV, VISION_CSV, VisionLog, write_path_csv

    write_path_csv(out / PATH_CSV, start.line.points_m)
    stats = VisionLog(out / VISION_CSV)
    return start, stats, vision_measure(scene, perception, stats, on_frame)


def headless_vision(cfg, scenario, out: Path):
    """The synthetic camera in the loop for a sim nobody watches (a sweep's cell, a
    benchmark): as `sim` sets it up, its recording.rrd, path.csv and vision.csv in ``out``.
    Returns (start, vision log, measure hook, close): ``close()`` after the run."""
    from wmrtrack.app import viz

    rec = viz.open_recording(out / "recording.rrd", with_camera=True)
    stream = viz.SeriesStream(
        rec,
        d_m=cfg.robot.point_offset_m,
        half_axle_m=cfg.robot.half_axle_m,
        per_frame=True,
        live=False,
    )
    start, stats, measure = _vision_setup(cfg, scenario, rec, stream, out)

    def close() -> None:
        stats.close()
        stream.close()
        viz.close(rec)

    return start, stats, measure, close


def run_headless(cfg, scenario, camera: str, controller_gains: Any = None) -> SimResult:
    """One sim nobody watches (a sweep's cell, a benchmark, a test): ``camera`` "none" (the
    loop sees the true pose) or "synthetic" (:func:`headless_vision`, its files in a
    temporary folder removed after the run)."""
    if camera == "none":
        return run_sim(cfg, scenario, controller_gains=controller_gains)
    if camera != "synthetic":
        raise ValueError(f"a headless sim's camera is 'none' or 'synthetic', not {camera!r}")
    with tempfile.TemporaryDirectory() as tmp:
        start, _, measure, close = headless_vision(cfg, scenario, Path(tmp))
        try:
            return run_sim(
                cfg, scenario, measure=measure, path=start.path, controller_gains=controller_gains
            )
        finally:
            close()


def _latency(cols) -> dict:
    age = cols["pose_age_s"][np.isfinite(cols["pose_age_s"])] * 1e3
    if not len(age):
        return {"pose_age_mean_ms": None, "pose_age_max_ms": None}
    return {
        "pose_age_mean_ms": round(float(age.mean()), 3),
        "pose_age_max_ms": round(float(age.max()), 3),
    }


def run(args: argparse.Namespace) -> int:
    if args.record is not None and args.camera == "none":
        raise UserError("--record needs a camera (there are no frames with --camera none)")
    if args.record is not None:
        from wmrtrack.app.session import check_record_folder

        check_record_folder(args.record)
    scenario_file = Path(args.scenario) if Path(args.scenario).is_file() else None
    inputs = [
        (args.record, "the --record folder"),
        (args.config, "the --config file"),
        (scenario_file, "the --scenario file"),
        (args.plant, "the --plant file"),
    ]
    with OutputFolder(args.out, "sim", inputs=inputs) as folder:
        summary, outputs = _simulate(args, folder.path)
    if not args.quiet:
        print(report.text_summary(summary))
        print("wrote " + ", ".join(str(folder.shown_path(p)) for p in outputs))
        print(f"open the recording with:  rerun {folder.shown / 'recording.rrd'}")
    if summary["stop_reason"] in SAFETY_STOPS:
        # like `run`: scripts, sweeps and benchmarks must see that the run did not finish
        print(f"wmrtrack sim: safety stop: {summary['stop_reason']}", file=sys.stderr)
        return EXIT_SAFETY_STOP
    return 0


def _simulate(args: argparse.Namespace, out: Path) -> tuple[dict, list[Path]]:
    """The run, writing everything into ``out`` (the output folder's temporary twin)."""
    from wmrtrack.app import viz

    # resolved here, so that a recording's config.json holds the latency the loop assumed
    cfg = with_assumed_latency(_load(args), simulated=True)
    scenario = load_scenario(args.scenario)
    truth = None
    if args.plant is not None:
        from wmrtrack.app.sim.plant_file import load_plant

        truth = load_plant(args.plant, cfg)
    excitation = excitation_from_args(args, cfg.sim.seed)
    measure = path = start = stats = recorder = None
    if args.record is not None:
        from wmrtrack.app.session import open_recorder

        recorder = open_recorder(args.record, cfg, simulated_time=True)
        if excitation is not None:
            recorder.write_json("excitation", excitation)
    rec = viz.open_recording(
        out / "recording.rrd",
        spawn=args.viewer,
        connect_url=args.connect,
        with_camera=args.camera != "none",
        floor_xy_m=scenario.path.points_m,
        # the oldest a pose gets: the simulated camera's latency and jitter, and a period
        pose_age_max_s=cfg.sim.camera_latency_s + cfg.sim.frame_jitter_s + 1 / cfg.rates.camera_hz,
    )
    # the series go to the viewer while the run goes (every 0.2 s of simulated time)
    stream = viz.SeriesStream(
        rec,
        d_m=cfg.robot.point_offset_m,
        half_axle_m=cfg.robot.half_axle_m,
        per_frame=args.camera != "none",
        live=bool(args.viewer or args.connect),
    )
    if args.camera == "synthetic":
        marker = truth.marker if truth is not None else None
        start, stats, measure = _vision_setup(cfg, scenario, rec, stream, out, recorder, marker)
        path = start.path
    progress = report.Progress("sim", args.quiet)
    log = TeeLog(RunLogWriter(out / "log.csv"), stream)
    if recorder is not None:
        log = TeeLog(log, RunLogWriter(recorder.log_path))
    wall0 = time.perf_counter()
    try:
        result = run_sim(
            cfg,
            scenario,
            args.seconds,
            measure=measure,
            sink=log,
            progress=progress,
            path=path,
            truth=truth,
            excitation=excitation,
        )
    finally:
        log.close()
        if stats is not None:
            stats.close()
        progress.finish()
        if recorder is not None:
            recorder.close()
    wall = time.perf_counter() - wall0
    cols = read_run_log(out / "log.csv")
    summary = {
        "mode": "sim",
        "scenario": scenario.name,
        "camera": args.camera,
        "seed": cfg.sim.seed,
        "sim_time_s": round(result.sim_time_s, 4),
        "wall_s": round(wall, 4),
        "realtime_factor": round(result.sim_time_s / wall, 2) if wall > 0 else None,
        **control_summary(cols, scenario.path, cfg.reference, cfg.robot.point_offset_m),
        "latency": _latency(cols),
        "latency_ms": latency_summary(result.latency_s),
        "stop_reason": result.stop_reason,
    }
    if recorder is not None:
        summary["recording"] = {"folder": str(args.record), **recorder.stats().__dict__}
    if stats is not None:
        summary["vision"] = {**stats.summary(), "path_error_mm": start.path_error_mm}
    outputs = report.write_outputs(
        out,
        summary,
        cols,
        scenario.path,
        cfg.robot.point_offset_m,
        half_axle_m=cfg.robot.half_axle_m,
        plots=not args.no_plots,
        rec=rec,
        streamed=True,
        latency_s=result.latency_s,
    )
    if stats is not None:  # what vision saw: written as the run went
        from wmrtrack.app.vision_log import PATH_CSV, VISION_CSV

        outputs[2:2] = [out / VISION_CSV, out / PATH_CSV]
    return summary, outputs
