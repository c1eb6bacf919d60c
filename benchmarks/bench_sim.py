"""Speed of the simulated closed loop (`wmrtrack sim`), single core.

Prints, as medians over repeats: wall time for the paper scenario, the real-time factor
(simulated / wall seconds), and the cost relative to integrating the plant alone for the
same simulated time, measured in the same run (the baseline). The last row is the default
`wmrtrack sim`: the synthetic camera's renderer, vision and the recording in the loop, from
set-up to the closed recording.

    python benchmarks/bench_sim.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time

from wmrtrack.app.config import load_config
from wmrtrack.app.sim.loop import CONTINUOUS, plant_config, run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.types import Torques
from wmrtrack.drivers.sim.plant import RobotPlant


def _plant_only(cfg, seconds: float) -> float:
    plant = RobotPlant(plant_config(cfg), load_scenario("paper").start_pose(0.08))
    plant.apply_torque(Torques(0.01, 0.012))
    t0 = time.perf_counter()
    steps = round(seconds * cfg.rates.plant_hz)
    for _ in range(steps):
        plant.advance(1.0 / cfg.rates.plant_hz)
    return time.perf_counter() - t0


def _synthetic_once(cfg, scenario) -> tuple[float, float, float]:
    """(simulated s, wall s, plant-only s) of one default `sim` (synthetic camera)."""
    from wmrtrack.app.commands.sim import run_headless

    t0 = time.perf_counter()
    res = run_headless(cfg, scenario, "synthetic")
    wall = time.perf_counter() - t0
    return res.sim_time_s, wall, _plant_only(cfg, res.sim_time_s)


def _synthetic_rows(scenario, repeats: int) -> list[tuple]:
    """The default sim (synthetic camera, vision, the recording) as `wmrtrack sim` runs it.

    Its renderer before issue 17's redesign cannot be run from this code; compare with an
    older checkout running this same script (the issue's note quotes both, back to back).
    """
    cfg = load_config()
    runs = [_synthetic_once(cfg, scenario) for _ in range(repeats)]
    sim_t = runs[0][0]
    wall = statistics.median(r[1] for r in runs)
    base = statistics.median(r[2] for r in runs)
    return [("synthetic camera (default sim)", sim_t, wall, sim_t / wall, wall / base)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    scenario = load_scenario("paper")
    rows = []
    for label, overrides in [
        ("two-rate (30 Hz / 200 Hz)", []),
        ("continuous (1 kHz)", list(CONTINUOUS)),
        ("two-rate, 2 frames latency", ["sim.camera_latency_s=0.0666667"]),
    ]:
        cfg = load_config(overrides=overrides)
        walls, bases, sim_t = [], [], 0.0
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = run_sim(cfg, scenario)
            walls.append(time.perf_counter() - t0)
            sim_t = res.sim_time_s
            bases.append(_plant_only(cfg, sim_t))
        wall, base = statistics.median(walls), statistics.median(bases)
        rows.append((label, sim_t, wall, sim_t / wall, wall / base))
    rows += _synthetic_rows(scenario, max(1, args.repeats // 2))
    print(f"sim benchmark, paper scenario, median of {args.repeats} (synthetic: of fewer)")
    print(f"{'setting':32} {'sim s':>7} {'wall s':>8} {'× real time':>12} {'× plant-only':>13}")
    for label, sim_t, wall, rtf, ratio in rows:
        print(f"{label:32} {sim_t:7.2f} {wall:8.3f} {rtf:12.1f} {ratio:13.2f}")


if __name__ == "__main__":
    main()
