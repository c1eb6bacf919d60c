"""The paper's law against its peers in the same loop (control/controllers.py).

Every controller on every scenario and reference speed, in the full simulated loop (the
synthetic camera and vision by default, `--camera none` for the true pose), with the
default latency and its compensation, the same limits and the same inner loop. Per run:

- settle: as app/summary.py judges it (|e1|, |e2| < 2 mm, |e3| < 1° held up to the first
  curvature change) at the point the law tracks (P for paper / paper-exact / stanley, the
  axle midpoint for kanayama / rpp); for the laws without a moving reference point (rpp,
  stanley) on cross-track alone (< 2 mm);
- cross-track RMS / max of the tracked point and of P and the axle midpoint after settle
  (from the first curvature change when it never settles), true pose against true path;
- timing: the time the tracked point comes within END_MM of the path end, less length / v_r;
- peak torque (the whole run) and torque chatter (after settle, app/summary.py's measure).

Ratios are against the best controller of the scenario on the tracked point's RMS.
`--tune` first runs a short equal grid for each peer (camera none) and writes the best gains
to data/controllers/NAME.toml. Writes a table to stdout and results.json to --out.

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
END_MM = 5.0  # [mm] the tracked point this near the path end has arrived
TRACKS_AXLE = {"kanayama", "rpp"}
FOLLOWERS = {"rpp", "stanley"}  # follow the path without the moving R
# the equal tuning budget: 9 cells per peer, 3 values of its two main gains, on the paper
# and S-curve scenarios at both speeds, camera none; the score is the mean tracked-point RMS
GRIDS = {
    "kanayama": {"ky": (100.0, 400.0, 1600.0), "ktheta": (5.0, 20.0, 60.0)},
    "rpp": {"lookahead_m": (0.06, 0.12, 0.2), "min_radius_m": (0.15, 0.3, 0.6)},
    "stanley": {"k": (0.5, 2.0, 6.0), "k_heading": (0.5, 1.0, 1.5)},
}
TUNE_ON = (("paper", 0.1), ("s-curve", 0.1), ("paper", 0.3), ("s-curve", 0.3))


def run_one(scenario: str, speed: float, controller: str, camera: str, gains=None) -> dict:
    """One sim; its figures (JSON-ready)."""
    from wmrtrack.app.config import load_config
    from wmrtrack.app.peers import PEER_GAINS, peer_gains
    from wmrtrack.app.runlog import records_to_columns
    from wmrtrack.app.sim.loop import run_sim
    from wmrtrack.app.sim.scenario import load_scenario
    from wmrtrack.app.summary import settle_time, time_reaching, torque_chatter, true_error_columns

    cfg = load_config(
        overrides=[f"control.controller={controller!r}", f"reference.speed_mps={speed!r}"]
    )
    sc = load_scenario(scenario)
    g = peer_gains(controller, gains) if controller in PEER_GAINS else None
    t0 = time.perf_counter()
    measure, path = None, None
    with tempfile.TemporaryDirectory() as tmp:
        if camera == "synthetic":
            from wmrtrack.app import viz
            from wmrtrack.app.commands.sim import _vision_setup

            rec = viz.open_recording(Path(tmp) / "recording.rrd", with_camera=True)
            start, stats, measure = _vision_setup(cfg, sc, rec, Path(tmp))
            path = start.path
        res = run_sim(cfg, sc, measure=measure, path=path, controller_gains=g)
        if camera == "synthetic":
            stats.close()
    wall = time.perf_counter() - t0
    cols = records_to_columns(res.records)
    d = cfg.robot.point_offset_m
    t = cols["t_s"] - cols["t_s"][0]
    x, y, h = cols["true_x_m"], cols["true_y_m"], cols["true_heading_rad"]
    px, py = x + d * np.cos(h), y + d * np.sin(h)
    cross_p = sc.path.distance_to(px, py) * 1e3
    cross_o = sc.path.distance_to(x, y) * 1e3
    tracked = cross_o if controller in TRACKS_AXLE else cross_p
    tx, ty = (x, y) if controller in TRACKS_AXLE else (px, py)
    end = sc.path.at(sc.path.length_m)
    near_end = np.nonzero(np.hypot(tx - end.x_m, ty - end.y_m) * 1e3 < END_MM)[0]
    t_end = float(t[near_end[0]]) if len(near_end) else None
    # settle as app/summary.py judges it, up to the first curvature change: e1, e2, e3 of the
    # tracked point against R for the laws that track R; cross-track alone for the followers
    changes = sc.path.curvature_changes_m()
    t_change = time_reaching({**cols, "t_s": t}, float(changes[0])) if len(changes) else t[-1]
    if controller in FOLLOWERS:
        z = np.zeros(len(t))
        settle = settle_time(t, z, np.where(np.isfinite(tracked), tracked, 1e9) / 1e3, z, t_change)
    else:
        e1, e2, e3 = true_error_columns(cols, 0.0 if controller in TRACKS_AXLE else d)
        settle = settle_time(t, e1, e2, e3, t_change)
    active = np.isin(cols["phase"], ("tracking", "ending"))
    after = active & (t >= (settle if settle is not None else t_change))
    tau = np.maximum(np.abs(cols["tau_r_nm"]), np.abs(cols["tau_l_nm"]))
    ch = [torque_chatter(t, cols[c], after) for c in ("tau_r_nm", "tau_l_nm")]

    def rms(a):
        return round(float(np.sqrt(np.mean(a[after] ** 2))), 4) if np.any(after) else None

    def mx(a):
        return round(float(np.max(a[after])), 4) if np.any(after) else None

    return {
        "scenario": scenario,
        "speed_mps": speed,
        "controller": controller,
        "camera": camera,
        "stop_reason": res.stop_reason,
        "settle_s": None if settle is None else round(settle, 3),
        "tracked_point": "axle" if controller in TRACKS_AXLE else "P",
        "tracked_rms_mm": rms(tracked),
        "tracked_max_mm": mx(tracked),
        "p_rms_mm": rms(cross_p),
        "p_max_mm": mx(cross_p),
        "axle_rms_mm": rms(cross_o),
        "axle_max_mm": mx(cross_o),
        "timing_s": None if t_end is None else round(t_end - sc.path.length_m / speed, 3),
        "tau_peak_nm": round(float(np.max(tau)), 4),
        "tau_peak_after_settle_nm": round(float(np.max(tau[after])), 4) if np.any(after) else None,
        "chatter_nm": round(float(np.sqrt(np.mean(np.square(ch)))), 5)
        if all(c is not None for c in ch)
        else None,
        "sim_s": round(res.sim_time_s, 2),
        "wall_s": round(wall, 2),
    }


def _score(rows: list[dict]) -> float:
    vals = [r["tracked_rms_mm"] for r in rows]
    return float(np.mean(vals)) if all(v is not None for v in vals) else math.inf


def tune(pool, camera: str) -> dict[str, dict]:
    """The grid of GRIDS per peer; the best cell's gains, written to data/controllers/."""
    from wmrtrack.app.peers import CONTROLLER_DIR

    best: dict[str, dict] = {}
    for name, grid in GRIDS.items():
        keys = list(grid)
        cells = [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*grid.values())]
        jobs = {
            (i, sc, v): pool.submit(run_one, sc, v, name, camera, cell)
            for i, cell in enumerate(cells)
            for sc, v in TUNE_ON
        }
        scores = [
            _score([jobs[(i, sc, v)].result() for sc, v in TUNE_ON]) for i in range(len(cells))
        ]
        i = int(np.argmin(scores))
        best[name] = {"gains": cells[i], "score_mm": scores[i], "grid": grid}
        print(f"tuned {name}: {cells[i]} mean tracked RMS {scores[i]:.3f} mm", flush=True)
        lines = [
            f"# {name} gains: best of benchmarks/bench_controllers.py --tune's grid {grid}",
            f"# (mean cross-track RMS {scores[i]:.3f} mm of its tracked point on {TUNE_ON},",
            f"# camera {camera})",
            "[gains]",
            *(f"{k} = {v!r}" for k, v in cells[i].items()),
        ]
        (CONTROLLER_DIR / f"{name}.toml").write_text("\n".join(lines) + "\n")
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", choices=("synthetic", "none"), default="synthetic")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tune", action="store_true", help="tune the peers first (camera none)")
    ap.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    ap.add_argument("--speeds", nargs="*", type=float, default=list(SPEEDS))
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    ap.add_argument("--out", type=Path, default=Path("out/bench_controllers"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        tuned = tune(pool, "none") if args.tune else {}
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
