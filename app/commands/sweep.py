"""`wmrtrack sweep SPEC.toml`: many `sim` runs over a grid of settings, on local processes.

A spec names the scenarios, the camera ("none" or "synthetic"), the seeds and a grid of
config keys (dotted, as `--set` takes them, e.g. ``"gains.k2" = [500.0, 1000.0]``); every
combination is one cell, one `sim` run. Each cell's result depends only on its settings and
seed (the sim is deterministic), never on the order or the number of workers. Writes
``sweep.csv``, ``sweep.json`` (rows and the best cell per scenario by cross-track RMS) and
``tradeoff.png`` (cross-track RMS against peak torque after settle) into ``--out``, all at
the end: a failed sweep leaves nothing half-written. The Ray engine of issue 17 is not
implemented.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from wmrtrack.app.config import Range, load_config, ranged, read_toml, short_repr
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import OutputFolder

SPEC_KEYS = {"scenarios", "camera", "seeds", "grid"}
# one process per worker: more than this on a laptop is a mistake, not a speed-up
JOBS_RANGE = Range(1, 256, "processes")
# scenarios × seeds × cells; a 20 s sim takes ~1 s, so 10 000 runs is hours on two cores.
# A bigger grid (a typo like 1000 × 1000 values) would otherwise spend minutes validating
# and then days running; it is refused with its size instead
MAX_RUNS = 10_000
FIGURES = (
    "settle_s",
    "cross_track_rms_mm",
    "cross_track_max_mm",
    "tau_max_nm",
    "tau_max_after_settle_nm",
    "torque_chatter_nm_rms",
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="many sim runs over a grid of settings (local processes)")
    p.add_argument("spec", type=Path, help="sweep spec TOML (see data/sweeps/example.toml)")
    p.add_argument("--out", type=Path, default=Path("out/sweep"), help="output folder")
    p.add_argument(
        "--jobs",
        type=ranged(JOBS_RANGE, int),
        default=min(os.cpu_count() or 1, int(JOBS_RANGE.hi)),
        help=f"worker processes, {JOBS_RANGE} (default: the cores)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def load_spec(path: Path) -> tuple[list[str], str, list[int], list[dict[str, Any]]]:
    """(scenarios, camera, seeds, cells: one dict of config key → value each); UserError
    (exit 2) for unknown keys, an empty grid or a value the config refuses."""
    raw = read_toml(path)
    unknown = sorted(set(raw) - SPEC_KEYS)
    if unknown:
        raise UserError(
            f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(SPEC_KEYS))})"
        )
    scenarios = raw.get("scenarios", ["paper"])
    camera = raw.get("camera", "none")
    seeds = raw.get("seeds", [0])
    grid = raw.get("grid", {})
    if (
        not isinstance(scenarios, list)
        or not scenarios
        or not all(isinstance(s, str) for s in scenarios)
    ):
        raise UserError(f"{path}: scenarios must be a non-empty list of names")
    if camera not in ("none", "synthetic"):
        raise UserError(f"{path}: camera must be 'none' or 'synthetic', got {short_repr(camera)}")
    if not isinstance(seeds, list) or not seeds or not all(type(s) is int for s in seeds):
        raise UserError(f"{path}: seeds must be a non-empty list of integers")
    if not isinstance(grid, dict) or not grid:
        raise UserError(f"{path}: the grid is empty (give [grid] at least one key with values)")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise UserError(f"{path}: grid.{key} must be a non-empty list of values")
    runs = len(scenarios) * len(seeds) * math.prod(len(v) for v in grid.values())
    if runs > MAX_RUNS:
        raise UserError(
            f"{path}: {runs} runs (scenarios × seeds × grid cells); at most {MAX_RUNS} "
            "in one sweep: split it into several"
        )
    keys = list(grid)
    cells = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]
    for cell in cells:  # every value through the config's own checks, before anything runs
        try:
            load_config(overrides=_overrides(cell, 0))
        except UserError as exc:
            # the config's message names `--set`; the user wrote the value in the spec
            raise UserError(f"{path}: grid: {str(exc).removeprefix('--set: ')}") from None
    return scenarios, camera, seeds, cells


def _overrides(cell: dict[str, Any], seed: int) -> list[str]:
    return [*(f"{k}={json.dumps(v)}" for k, v in cell.items()), f"sim.seed={seed}"]


def run_cell(scenario: str, camera: str, seed: int, cell: dict[str, Any]) -> dict[str, Any]:
    """One `sim` run and its figures (as summary.json has them)."""
    from wmrtrack.app.runlog import records_to_columns
    from wmrtrack.app.sim.loop import run_sim
    from wmrtrack.app.sim.scenario import load_scenario
    from wmrtrack.app.summary import control_summary

    cfg = load_config(overrides=_overrides(cell, seed))
    sc = load_scenario(scenario)
    measure = path = None
    with tempfile.TemporaryDirectory() as tmp:
        close = None
        if camera == "synthetic":
            from wmrtrack.app.commands.sim import headless_vision

            start, _, measure, close = headless_vision(cfg, sc, Path(tmp))
            path = start.path
        try:
            res = run_sim(cfg, sc, measure=measure, path=path)
        finally:
            if close is not None:
                close()
    s = control_summary(
        records_to_columns(res.records), sc.path, cfg.reference, cfg.robot.point_offset_m
    )
    return {
        "scenario": scenario,
        "seed": seed,
        **cell,
        "stop_reason": res.stop_reason,
        **{k: s[k] for k in FIGURES},
    }


def _plot(rows: list[dict], file: Path) -> None:
    import matplotlib.pyplot as plt

    from wmrtrack.app import plots  # noqa: F401  (selects the Agg backend)

    fig, ax = plt.subplots(figsize=(6, 4))
    for sc in sorted({r["scenario"] for r in rows}):
        pts = [
            (r["tau_max_after_settle_nm"], r["cross_track_rms_mm"])
            for r in rows
            if r["scenario"] == sc
            and r["cross_track_rms_mm"] is not None
            and r["tau_max_after_settle_nm"] is not None
        ]
        if pts:
            ax.scatter(*zip(*pts, strict=True), label=sc, s=14)
    ax.set_xlabel("peak torque after settle [N·m]")
    ax.set_ylabel("cross-track RMS [mm]")
    ax.set_title("sweep: tracking against torque")
    if ax.get_legend_handles_labels()[0]:  # no scored cell: no points, no legend
        ax.legend()
    fig.tight_layout()
    fig.savefig(file, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    scenarios, camera, seeds, cells = load_spec(args.spec)
    tasks = [(sc, camera, seed, cell) for sc in scenarios for seed in seeds for cell in cells]
    # like sim's --out: refused before any cell runs when it is another program's folder or
    # an input (the spec, a scenario file), written whole at the end
    inputs = [(args.spec, "the sweep spec")] + [
        (sc, "a scenario file of the spec") for sc in scenarios if Path(sc).is_file()
    ]
    with OutputFolder(args.out, "sweep", inputs=inputs) as folder:
        with ProcessPoolExecutor(min(args.jobs, len(tasks))) as pool:
            futures = [pool.submit(run_cell, *t) for t in tasks]
            rows = []
            for i, f in enumerate(futures):
                rows.append(f.result())
                if not args.quiet:
                    print(f"\rsweep: {i + 1}/{len(tasks)} cells", end="", flush=True)
        if not args.quiet:
            print()
        best = {}
        for sc in scenarios:
            scored = [
                r for r in rows if r["scenario"] == sc and r["cross_track_rms_mm"] is not None
            ]
            if scored:
                best[sc] = min(scored, key=lambda r: r["cross_track_rms_mm"])
        with open(folder.path / "sweep.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        (folder.path / "sweep.json").write_text(json.dumps({"rows": rows, "best": best}, indent=1))
        _plot(rows, folder.path / "tradeoff.png")
    if not args.quiet:
        for sc, r in best.items():
            settings = ", ".join(f"{k}={r[k]}" for k in cells[0])
            print(f"best on {sc}: {settings}: {r['cross_track_rms_mm']} mm RMS")
        print(f"wrote sweep.csv, sweep.json, tradeoff.png in {args.out}")
    return 0
