"""Tracking against camera latency, with delay compensation off and on.

The paper scenario on simulated time, with ±3 ms jitter on every frame and 5 % of the
frames dropped, 1024-count encoders and the twist observer (the default config with only the
camera timing changed). Figures are of the true point P against the true path, after the
run settles; with compensation on they are medians over seeds 0–4. Deterministic.

    python benchmarks/bench_latency.py            # everything (~6 min on one core)
    python benchmarks/bench_latency.py --quick    # camera none only, one seed

Tables:
1. camera none, latency 0–10 frames: off vs on;
2. the same with odometry errors (right wheel radius +2 %, half axle +3 %, 2 % slip);
3. the assumed latency one frame off the true one;
4. the kinematic law on every wheel-speed sample vs once per frame;
5. the full synthetic-camera loop (renderer → vision) at 0, 2, 5 and 10 frames: off vs on.
"""

from __future__ import annotations

import statistics
import sys
from collections.abc import Sequence

import numpy as np

from wmrtrack.app.config import Config, load_config
from wmrtrack.app.runlog import records_to_columns
from wmrtrack.app.sim.loop import run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary, true_error_columns

FRAME_S = 1.0 / 30.0
LATENCIES = (0, 1, 2, 3, 4, 5, 6, 8, 10)
CAMERA_LATENCIES = (0, 2, 5, 10)
SEEDS = (0, 1, 2, 3, 4)
TIMING = ["sim.frame_jitter_s=0.003", "sim.frame_drop=0.05"]
ODOMETRY_ERRORS = [
    "sim.wheel_radius_error_right=0.02",
    "sim.half_axle_error=0.03",
    "sim.wheel_slip_noise=0.02",
]
FIGURES = (
    "settle_s",
    "cross_track_rms_mm",
    "cross_track_max_mm",
    "tau_max_after_settle_nm",
    "torque_chatter_nm_rms",
)
SCENARIO = load_scenario("paper")


def _config(frames: float, compensate: bool, seed: int, extra: Sequence[str]) -> Config:
    return load_config(
        overrides=[
            f"sim.camera_latency_s={frames * FRAME_S!r}",
            f"estimator.delay_compensation={'true' if compensate else 'false'}",
            f"sim.seed={seed}",
            *TIMING,
            *extra,
        ]
    )


def _measure(cfg: Config, camera: bool) -> dict:
    measure = path = None
    if camera:
        from wmrtrack.app.perception import Perception
        from wmrtrack.app.sim.camera import (
            detect_start,
            synthetic_camera_model,
            synthetic_scene,
            vision_measure,
        )
        from wmrtrack.app.vision_log import VisionLog

        cam = synthetic_camera_model(cfg)
        scene = synthetic_scene(cfg, cam, SCENARIO.path.points_m)
        perception = Perception(cam, cfg)
        start = detect_start(cfg, SCENARIO, cam, scene, perception)
        measure, path = vision_measure(scene, perception, VisionLog()), start.path
    res = run_sim(cfg, SCENARIO, measure=measure, path=path)
    cols = records_to_columns(res.records)
    s = control_summary(cols, SCENARIO.path, cfg.reference, cfg.robot.point_offset_m)
    e1, _, _ = true_error_columns(cols, cfg.robot.point_offset_m)
    late = cols["t_s"] >= cols["t_s"][0] + 3.0
    s["e1_mean_late_mm"] = float(np.nanmean(e1[late]) * 1e3) if np.any(late) else None
    s["stop"] = res.stop_reason
    return s


def _median(runs: list[dict], key: str) -> float | None:
    values = [r[key] for r in runs if r.get(key) is not None]
    # a run that never settled has no figure: the median over seeds needs all of them
    return statistics.median(values) if len(values) == len(runs) else None


def _fmt(v: float | None, width: int, nd: int) -> str:
    return f"{'—':>{width}}" if v is None else f"{v:{width}.{nd}f}"


def _row(label: str, runs: list[dict]) -> str:
    widths = ((7, 2), (7, 3), (7, 3), (8, 3), (8, 4))
    cells = [_fmt(_median(runs, k), w, nd) for k, (w, nd) in zip(FIGURES, widths, strict=True)]
    stops = {r["stop"] for r in runs}
    return f"{label:26} " + " ".join(cells) + f"  {'/'.join(sorted(stops))}"


HEADER = (
    f"{'':26} {'settle':>7} {'CT rms':>7} {'CT max':>7} {'τ max':>8} {'chatter':>8}  stop\n"
    f"{'':26} {'s':>7} {'mm':>7} {'mm':>7} {'N·m':>8} {'N·m rms':>8}"
)


def _table(title: str, latencies: Sequence[int], extra: Sequence[str], camera: bool, seeds) -> None:
    print(f"\n{title}\n{HEADER}")
    for frames in latencies:
        off = [_measure(_config(frames, False, 0, extra), camera)]
        on = [_measure(_config(frames, True, seed, extra), camera) for seed in seeds]
        ms = frames * FRAME_S * 1e3
        print(_row(f"{frames:2d} frames ({ms:3.0f} ms) off", off))
        print(_row(f"{frames:2d} frames ({ms:3.0f} ms) on", on), flush=True)


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    seeds = SEEDS[:1] if quick else SEEDS
    n = len(seeds)
    print("camera latency vs delay compensation — paper scenario, ±3 ms jitter, 5 % drops,")
    print(f"1024-count encoders; 'on' rows are medians over {n} seed(s), 'off' rows seed 0;")
    print("'—': the run never settled (|e1|, |e2| < 2 mm, |e3| < 1° before the arc)")
    _table("1. camera none", LATENCIES, [], False, seeds)
    _table(
        "2. camera none, odometry errors (r_R +2 %, b +3 %, 2 % slip)",
        LATENCIES,
        ODOMETRY_ERRORS,
        False,
        seeds,
    )
    print("\n3. assumed latency one frame off the simulated one (camera none, seed 0)")
    print(
        f"{'true / assumed':26} {'settle s':>8} {'CT rms mm':>9} {'CT max mm':>9} "
        f"{'e1 after 3 s mm':>15}"
    )
    for true_f, assumed_f in ((5, 4), (5, 6), (10, 9), (10, 11)):
        extra = [f"camera.latency_s={assumed_f * FRAME_S!r}"]
        s = _measure(_config(true_f, True, 0, extra), False)
        print(
            f"{f'{true_f} / {assumed_f} frames':26} {_fmt(s['settle_s'], 8, 2)} "
            f"{_fmt(s['cross_track_rms_mm'], 9, 3)} {_fmt(s['cross_track_max_mm'], 9, 3)} "
            f"{_fmt(s['e1_mean_late_mm'], 15, 2)}"
        )
    print("\n4. compensation on: the kinematic law on every wheel-speed sample (200 Hz) or")
    print(f"   once per frame (30 Hz), camera none, median over {n} seed(s)\n{HEADER}")
    for frames in (2, 5, 10):
        for label, flag in (("per sample", "true"), ("per frame", "false")):
            extra = [f"estimator.outer_at_telemetry_rate={flag}"]
            runs = [_measure(_config(frames, True, seed, extra), False) for seed in seeds]
            print(_row(f"{frames:2d} frames, {label}", runs), flush=True)
    if not quick:
        _table("5. synthetic camera → vision", CAMERA_LATENCIES, [], True, seeds)


if __name__ == "__main__":
    main(sys.argv[1:])
