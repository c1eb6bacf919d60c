"""`wmrtrack sweep SPEC.toml`: many `sim` runs over a grid of settings, on local processes
or on Ray.

A spec names the scenarios, the camera ("none" or "synthetic"), the seeds and a grid of
config keys (dotted, as `--set` takes them, e.g. ``"gains.k2" = [500.0, 1000.0]``) and of a
peer controller's gains (``"peer.ky" = [...]`` with ``"control.controller" = ["kanayama"]``,
over data/controllers/NAME.toml); every combination is one cell, one `sim` run. Each
cell's result depends only on its settings and seed (the sim is deterministic), never on
the order, the number of workers or the engine: ``--engine local`` (the default) runs the
cells on a process pool of ``--jobs`` processes, ``--engine ray`` as Ray tasks
(app/ray_engine.py) on a local Ray instance of ``--jobs`` CPUs or, with
``--address ray://HOST:PORT``, on a cluster; Ray re-runs a cell whose worker died. The rows
come in the spec's order on either engine. Writes ``sweep.csv``, ``sweep.json`` (rows and
the best cell per scenario by the cross-track RMS of the point each law tracks, see
app/controller_figures.py) and ``tradeoff.png`` (cross-track RMS against peak torque after
settle) into ``--out``, all at the end: a failed sweep (a bad spec, Ray not installed, a
cluster that does not answer) leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from wmrtrack.app import ray_engine
from wmrtrack.app.config import Range, load_config, ranged, read_toml, short_repr
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import OutputFolder
from wmrtrack.app.sim.scenario import Scenario, load_scenario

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
# P for the paper's law and Stanley, the axle for Kanayama and pure pursuit: the figure
# that compares laws (app/controller_figures.py), and the one "best" is chosen by
TRACKED_FIGURES = ("tracked_point", "tracked_rms_mm", "tracked_max_mm")
# grid keys of a peer controller's gains (data/controllers/NAME.toml), e.g. "peer.ky"
PEER_PREFIX = "peer."


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="many sim runs over a grid of settings (local processes or Ray)"
    )
    p.add_argument("spec", type=Path, help="sweep spec TOML (see data/sweeps/example.toml)")
    p.add_argument("--out", type=Path, default=Path("out/sweep"), help="output folder")
    p.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help=f"local processes (default) or Ray tasks (needs {ray_engine.INSTALL_HINT})",
    )
    p.add_argument(
        "--address",
        metavar="ray://HOST:PORT",
        help="with --engine ray: the Ray cluster to run on (default: start a local instance "
        "of --jobs CPUs); one that does not answer in Ray Client's timeout (~30 s) is exit 4",
    )
    p.add_argument(
        "--jobs",
        type=ranged(JOBS_RANGE, int),
        help=f"worker processes, or the local Ray instance's CPUs, {JOBS_RANGE} "
        "(default: the cores); not with --address, where the cluster's CPUs decide",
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
            cfg = load_config(overrides=_overrides(cell, 0))
        except UserError as exc:
            # the config's message names `--set`; the user wrote the value in the spec
            raise UserError(f"{path}: grid: {str(exc).removeprefix('--set: ')}") from None
        _cell_gains(cell, cfg.control.controller, path)
    return scenarios, camera, seeds, cells


def _split(cell: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A cell's config keys and its peer gains (``peer.NAME`` → NAME)."""
    config = {k: v for k, v in cell.items() if not k.startswith(PEER_PREFIX)}
    gains = {k.removeprefix(PEER_PREFIX): v for k, v in cell.items() if k.startswith(PEER_PREFIX)}
    return config, gains


def _cell_gains(cell: dict[str, Any], controller: str, spec: Path | None = None) -> Any:
    """The peer controller's gains for a cell: data/controllers/NAME.toml, with the cell's
    ``peer.*`` values over it (None for the paper's laws, whose gains are config keys)."""
    from wmrtrack.app.peers import PEER_GAINS, peer_gains

    _, values = _split(cell)
    if controller not in PEER_GAINS:
        if values:
            raise UserError(
                f"{spec}: grid: peer.{next(iter(values))} is a peer controller's gain, but "
                f"the cell runs {controller!r} (set control.controller to one of "
                f"{', '.join(PEER_GAINS)})"
            )
        return None
    try:
        return peer_gains(controller, values)
    except UserError as exc:
        # peer_gains names the gains file; the user wrote the value in the spec
        raise UserError(f"{spec}: grid: {controller}: {str(exc).split(': ', 1)[1]}") from None


def _overrides(cell: dict[str, Any], seed: int) -> list[str]:
    config, _ = _split(cell)
    return [*(f"{k}={json.dumps(v)}" for k, v in config.items()), f"sim.seed={seed}"]


def run_cell(
    name: str, sc: Scenario, camera: str, seed: int, cell: dict[str, Any]
) -> dict[str, Any]:
    """One `sim` run and its figures (as summary.json has them); ``name`` is the scenario
    as the spec names it. The scenario comes loaded, so that a worker on another machine
    needs no file of the spec."""
    from wmrtrack.app.commands.sim import run_headless
    from wmrtrack.app.controller_figures import controller_figures
    from wmrtrack.app.runlog import records_to_columns
    from wmrtrack.app.summary import control_summary

    cfg = load_config(overrides=_overrides(cell, seed))
    res = run_headless(cfg, sc, camera, _cell_gains(cell, cfg.control.controller))
    cols = records_to_columns(res.records)
    d = cfg.robot.point_offset_m
    s = control_summary(cols, sc.path, cfg.reference, d)
    c = controller_figures(cols, sc.path, cfg.control.controller, d, cfg.reference.speed_mps)
    return {
        "scenario": name,
        "seed": seed,
        **cell,
        "stop_reason": res.stop_reason,
        **{k: s[k] for k in FIGURES},
        **{k: c[k] for k in TRACKED_FIGURES},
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


def _check_engine(args: argparse.Namespace) -> int:
    """The engine's options checked, and --jobs resolved, before anything runs."""
    if args.engine == "ray":
        ray_engine.check_available()
        if args.address is not None:
            ray_engine.check_address(args.address)
            if args.jobs is not None:
                raise UserError(
                    "--jobs sets the local processes or Ray instance; with --address the "
                    "cluster's CPUs decide how many cells run at once"
                )
    elif args.address is not None:
        raise UserError("--address is the Ray cluster to run on: it needs --engine ray")
    return args.jobs if args.jobs is not None else min(os.cpu_count() or 1, int(JOBS_RANGE.hi))


def _run_local(
    tasks: list[tuple], jobs: int, progress: Callable[[int], None] | None
) -> list[dict[str, Any]]:
    with ProcessPoolExecutor(min(jobs, len(tasks))) as pool:
        futures = [pool.submit(run_cell, *t) for t in tasks]
        rows = []
        for f in futures:
            rows.append(f.result())
            if progress is not None:
                progress(len(rows))
    return rows


def run(args: argparse.Namespace) -> int:
    scenarios, camera, seeds, cells = load_spec(args.spec)
    jobs = _check_engine(args)
    # loaded here once: a bad scenario is refused before any cell runs, and the cells of
    # a cluster carry their scenario with them
    loaded = {sc: load_scenario(sc) for sc in scenarios}
    tasks = [
        (sc, loaded[sc], camera, seed, cell) for sc in scenarios for seed in seeds for cell in cells
    ]

    def progress(done: int) -> None:
        # on stderr, as sim's and replay's: stdout holds the results, and a pipe took the
        # progress in with them
        print(f"\rsweep: {done}/{len(tasks)} cells", end="", file=sys.stderr, flush=True)

    def describe(i: int) -> str:
        sc, _, _, seed, cell = tasks[i]
        return f"{i + 1} ({sc}, seed {seed}, {', '.join(f'{k}={v}' for k, v in cell.items())})"

    # like sim's --out: refused before any cell runs when it is another program's folder or
    # an input (the spec, a scenario file), written whole at the end
    inputs = [(args.spec, "the sweep spec")] + [
        (sc, "a scenario file of the spec") for sc in scenarios if Path(sc).is_file()
    ]
    with OutputFolder(args.out, "sweep", inputs=inputs) as folder:
        shown = None if args.quiet else progress
        if args.engine == "ray":
            rows = ray_engine.run_tasks(
                run_cell, tasks, jobs=jobs, address=args.address, progress=shown, describe=describe
            )
        else:
            rows = _run_local(tasks, jobs, shown)
        if not args.quiet:
            print(file=sys.stderr)
        best = {}
        for sc in scenarios:
            scored = [r for r in rows if r["scenario"] == sc and r["tracked_rms_mm"] is not None]
            if scored:
                best[sc] = min(scored, key=lambda r: r["tracked_rms_mm"])
        with open(folder.path / "sweep.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        (folder.path / "sweep.json").write_text(json.dumps({"rows": rows, "best": best}, indent=1))
        _plot(rows, folder.path / "tradeoff.png")
    if not args.quiet:
        for sc, r in best.items():
            settings = ", ".join(f"{k}={r[k]}" for k in cells[0])
            print(f"best on {sc}: {settings}: {r['tracked_rms_mm']} mm RMS ({r['tracked_point']})")
        print(f"wrote sweep.csv, sweep.json, tradeoff.png in {args.out}")
    return 0
