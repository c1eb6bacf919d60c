"""Wall time of `wmrtrack sweep` on the local engine and on Ray, the same spec.

The spec is data/sweeps/gains-latency.toml: the 4 × 4 (k2, k4) grid × 2 camera latencies of
issue 17, 32 sims of the paper scenario. Each engine runs the whole command as a user does
(a fresh process: Python start, Ray's local instance started and shut down inside it for
Ray) with ``--jobs`` processes or CPUs; the local engine is the baseline of the same run.
Prints the median wall time of each over the repeats (engines alternated, so that a busy
spell of the machine falls on both), the ratio Ray / local (target: ≤ 1.5 on two cores)
and whether both wrote the same sweep.csv.

    python benchmarks/bench_sweep.py [--repeats N] [--jobs N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SPEC = Path(__file__).resolve().parent.parent / "data" / "sweeps" / "gains-latency.toml"
ENGINES = ("local", "ray")


def _sweep(engine: str, out: Path, jobs: int) -> float:
    argv = [sys.executable, "-m", "wmrtrack.app.cli", "sweep", str(SPEC), "--out", str(out)]
    argv += ["--engine", engine, "--jobs", str(jobs), "--quiet"]
    t0 = time.perf_counter()
    subprocess.run(argv, check=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=min(os.cpu_count() or 1, 2))
    args = ap.parse_args()
    walls: dict[str, list[float]] = {e: [] for e in ENGINES}
    same = True
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            tables = {}
            for engine in ENGINES:
                out = Path(tmp) / f"{engine}-{i}"
                walls[engine].append(_sweep(engine, out, args.jobs))
                tables[engine] = (out / "sweep.csv").read_bytes()
            same = same and tables["local"] == tables["ray"]
    local = statistics.median(walls["local"])
    print(
        f"sweep benchmark, {SPEC.name} (32 cells), --jobs {args.jobs}, "
        f"median of {args.repeats}; load average {load_start:.1f} at start, "
        f"{os.getloadavg()[0]:.1f} at end"
    )
    print(f"{'engine':8} {'wall s':>8} {'min s':>8} {'max s':>8} {'× local':>8}")
    for engine in ENGINES:
        w = walls[engine]
        med = statistics.median(w)
        print(f"{engine:8} {med:8.2f} {min(w):8.2f} {max(w):8.2f} {med / local:8.2f}")
    print(f"same sweep.csv on both engines: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
