"""The paper's law against its peers in the same loop (control/controllers.py).

Every controller on every scenario and reference speed, in the full simulated loop (the
synthetic camera and vision by default, `--camera none` for the true pose), with the
default latency and its compensation, the same limits and the same inner loop. Per run:

- settle: as app/summary.py judges it (|e1|, |e2| < 2 mm, |e3| < 1° held up to the first
  curvature change, or to where the reference starts turning if earlier) at the point the
  law tracks (P for paper / paper-exact / stanley, the axle midpoint for kanayama / rpp);
  for the laws without a moving reference point (rpp, stanley) on cross-track alone;
- cross-track RMS / max of the tracked point and of P and the axle midpoint after settle
  (from the first curvature change when it never settles), true pose against true path;
- timing: the time the tracked point comes within END_MM (app/controller_figures.py) of the
  path end, less length / v_r;
- peak torque (the whole run) and torque chatter (after settle, app/summary.py's measure).

Ratios are against the best controller of the scenario on the tracked point's RMS.
`--tune` first runs each law's equal budget, `wmrtrack sweep data/sweeps/tune-NAME.toml` (a
4 × 4 grid of its two main gains on two scenarios at both speeds, camera none), and writes the
peers' best gains to data/controllers/NAME.toml (the paper's law keeps the paper's gains;
its best cell is reported). Writes a table to stdout and results.json to --out.

    python benchmarks/bench_controllers.py [--camera synthetic|none] [--jobs 2] [--tune]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

CONTROLLERS = ("paper", "paper-exact", "kanayama", "rpp", "stanley")
SCENARIOS = ("paper", "s-curve", "tight-turn", "loop")
SPEEDS = (0.1, 0.3)
# each law's equal tuning budget: data/sweeps/tune-NAME.toml, 16 cells of its two main gains
TUNED = ("paper", "kanayama", "rpp", "stanley")


def run_one(scenario: str, speed: float, controller: str, camera: str, gains=None) -> dict:
    """One sim; its figures (JSON-ready)."""
    from wmrtrack.app.commands.sim import run_headless
    from wmrtrack.app.config import load_config
    from wmrtrack.app.controller_figures import controller_figures
    from wmrtrack.app.peers import PEER_GAINS, peer_gains
    from wmrtrack.app.runlog import records_to_columns
    from wmrtrack.app.sim.scenario import load_scenario

    cfg = load_config(
        overrides=[f"control.controller={controller!r}", f"reference.speed_mps={speed!r}"]
    )
    sc = load_scenario(scenario)
    g = peer_gains(controller, gains) if controller in PEER_GAINS else None
    t0 = time.perf_counter()
    res = run_headless(cfg, sc, camera, g)
    wall = time.perf_counter() - t0
    figures = controller_figures(
        records_to_columns(res.records), sc.path, controller, cfg.robot.point_offset_m, speed
    )
    return {
        "scenario": scenario,
        "speed_mps": speed,
        "controller": controller,
        "camera": camera,
        "stop_reason": res.stop_reason,
        **figures,
        "sim_s": round(res.sim_time_s, 2),
        "wall_s": round(wall, 2),
    }


def _sweep(spec: Path, jobs: int) -> list[dict]:
    """The rows of `wmrtrack sweep SPEC` (through its command, as a user runs it)."""
    from wmrtrack.app.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        if cli(["sweep", str(spec), "--out", str(out), "--jobs", str(jobs), "--quiet"]):
            raise SystemExit(f"bench_controllers: the sweep {spec} failed")
        return json.loads((out / "sweep.json").read_text())["rows"]


def _mean_by_cell(rows: list[dict], gains: list[str]) -> dict[tuple, float]:
    """Each gain cell's mean tracked-point RMS over the scenarios and speeds (inf when one
    of them never settled or scored)."""
    scores: dict[tuple, list] = {}
    for r in rows:
        scores.setdefault(tuple(r[k] for k in gains), []).append(r["tracked_rms_mm"])
    return {
        cell: float(np.mean(v)) if all(x is not None for x in v) else math.inf
        for cell, v in scores.items()
    }


def _round_two(spec: Path, best: dict[str, float], out: Path) -> Path:
    """Round 1's spec with each gain's values replaced by best · q^(±1/4, ±3/4), q the ratio
    of its round-1 ladder: 16 new cells interleaved around the best, written to ``out``."""
    from wmrtrack.app.config import read_toml

    raw = read_toml(spec)
    lines = []
    for key, values in raw["grid"].items():
        if key in best and len(values) > 1:
            q = (values[-1] / values[0]) ** (1.0 / (len(values) - 1))
            values = [round(best[key] * q**e, 6) for e in (-0.75, -0.25, 0.25, 0.75)]
        lines.append(f"{json.dumps(key)} = {json.dumps(values)}")
    text = "\n".join(
        [
            f"# round 2 of {spec.name}, around round 1's best {best}",
            f"scenarios = {json.dumps(raw['scenarios'])}",
            f"camera = {json.dumps(raw['camera'])}",
            f"seeds = {json.dumps(raw['seeds'])}",
            "[grid]",
            *lines,
        ]
    )
    path = out / f"round2-{spec.name}"
    path.write_text(text + "\n")
    return path


def tune(jobs: int, out: Path) -> dict[str, dict]:
    """Each law's equal budget, two rounds of 16 cells of its two main gains: round 1 is
    data/sweeps/tune-NAME.toml, round 2 the same grid interleaved around round 1's best
    (its spec is kept in ``out``), both through `wmrtrack sweep`; the best of the 32 cells
    by the mean tracked-point RMS over the spec's scenarios and speeds. The peers' best
    gains are written to data/controllers/; the paper's law keeps the paper's gains (its
    defaults), and its best cell is reported."""
    from wmrtrack.app.config import DATA_DIR
    from wmrtrack.app.peers import CONTROLLER_DIR

    result: dict[str, dict] = {}
    for name in TUNED:
        spec = DATA_DIR / "sweeps" / f"tune-{name}.toml"
        rows = _sweep(spec, jobs)
        gains = [k for k in rows[0] if k.startswith(("gains.", "peer."))]
        mean = _mean_by_cell(rows, gains)
        first = min(mean, key=mean.__getitem__)
        second = _round_two(spec, dict(zip(gains, first, strict=True)), out)
        mean.update(_mean_by_cell(_sweep(second, jobs), gains))
        cell = min(mean, key=mean.__getitem__)
        chosen = dict(zip((k.split(".", 1)[1] for k in gains), cell, strict=True))
        result[name] = {
            "gains": chosen,
            "score_mm": round(mean[cell], 4),
            "cells": len(mean),
            "round": 1 if cell == first else 2,
        }
        print(f"tuned {name}: {chosen} mean tracked RMS {mean[cell]:.3f} mm", flush=True)
        if name == "paper":
            continue
        lines = [
            f"# {name} gains: the best of {len(mean)} cells, two rounds from",
            f"# data/sweeps/tune-{name}.toml (mean cross-track RMS {mean[cell]:.3f} mm of its",
            "# tracked point over that spec's scenarios and speeds, camera none;",
            "# benchmarks/bench_controllers.py --tune)",
            "[gains]",
            *(f"{k} = {v!r}" for k, v in chosen.items()),
        ]
        (CONTROLLER_DIR / f"{name}.toml").write_text("\n".join(lines) + "\n")
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", choices=("synthetic", "none"), default="synthetic")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tune", action="store_true", help="tune every law first (camera none)")
    ap.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    ap.add_argument("--speeds", nargs="*", type=float, default=list(SPEEDS))
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    ap.add_argument("--out", type=Path, default=Path("out/bench_controllers"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tuned = tune(args.jobs, args.out) if args.tune else {}
    with ProcessPoolExecutor(args.jobs) as pool:
        cells = list(itertools.product(args.scenarios, args.speeds, args.controllers))
        futs = [pool.submit(run_one, sc, v, c, args.camera) for sc, v, c in cells]
        rows = [f.result() for f in futs]
    for sc, v in itertools.product(args.scenarios, args.speeds):
        group = [r for r in rows if r["scenario"] == sc and r["speed_mps"] == v]
        vals = [r["tracked_rms_mm"] for r in group if r["tracked_rms_mm"] is not None]
        best = min(vals) if vals else None
        for r in group:
            r["ratio_vs_best"] = (
                round(r["tracked_rms_mm"] / best, 3) if best and r["tracked_rms_mm"] else None
            )
    cols = [
        ("scenario", 10), ("speed_mps", 5), ("controller", 11), ("settle_s", 7),
        ("tracked_point", 5), ("tracked_rms_mm", 8), ("tracked_max_mm", 8), ("ratio_vs_best", 6),
        ("p_rms_mm", 8), ("p_max_mm", 8), ("axle_rms_mm", 8), ("axle_max_mm", 8),
        ("timing_s", 7), ("tau_peak_nm", 7), ("tau_peak_after_settle_nm", 7), ("chatter_nm", 8),
    ]  # fmt: skip
    print(f"controllers, camera {args.camera}, default latency with compensation")
    print(" ".join(f"{n[:w]:>{w}}" for n, w in cols))
    for r in rows:
        print(" ".join(f"{'-' if r[n] is None else r[n]!s:>{w}}"[: w + 1] for n, w in cols))
    out = {"camera": args.camera, "rows": rows, "tuned": tuned, "wall_s": time.perf_counter() - t0}
    (args.out / "results.json").write_text(json.dumps(out, indent=1))
    print(f"results.json in {args.out} ({out['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
