"""Per-stage time per frame of the default `wmrtrack sim` (synthetic camera), single core.

Runs the paper scenario once through the same entry as `wmrtrack sim` (headless vision,
run_sim) with timers around each stage, and prints median and p99 [ms] per call, and the
median as a ratio to a baseline of known cost timed in the same run on the same frames
(a 5×5 GaussianBlur of the frame, as bench_vision.py uses):

- render: the synthetic camera's frame (SyntheticScene.render), sim only;
- marker: vision's pose of the robot (Perception.locate: detection, refinement, σ);
- path: the live re-check of the tape along the path (Perception.check_path), timed on
  every frame here though `run` does it once per `safety.path_check_period_s`;
- control (outer): the kinematic law at the frame rate (TrackingLoop._outer_step);
- control (inner): the torque law at the telemetry rate (TrackingLoop.on_telemetry);
- codec: the host's side of the wire protocol, one message out (encode_message) and one
  batch of received bytes in (LinkHost.feed: COBS, CRC, decode, bookkeeping);
- whole frame: wall time from one frame's render to the next, everything of the sim in
  between (the inner ticks, the emulated board and the plant, the recording's camera view).

    python benchmarks/bench_stages.py [--seconds S] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import wmrtrack.drivers.link_host as link_host
from wmrtrack.app.commands.sim import headless_vision
from wmrtrack.app.config import load_config
from wmrtrack.app.loop import TrackingLoop
from wmrtrack.app.perception import Perception
from wmrtrack.app.sim.loop import run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

STAGES = [
    "baseline GaussianBlur",
    "render",
    "marker",
    "path",
    "control (outer)",
    "control (inner)",
    "codec out",
    "codec in",
    "whole frame",
]


class Timers:
    """Wall times per stage [s], collected by wrapping functions (no change to the code)."""

    def __init__(self) -> None:
        self.s: dict[str, list[float]] = defaultdict(list)
        self._undo: list[tuple[Any, str, Any]] = []

    def replace(self, owner: Any, name: str, fn: Callable) -> Callable:
        """Put ``fn`` in ``owner.name`` until :meth:`restore`; returns what was there."""
        original = getattr(owner, name)
        setattr(owner, name, fn)
        self._undo.append((owner, name, original))
        return original

    def wrap(self, owner: Any, name: str, stage: str) -> None:
        original = getattr(owner, name)
        times = self.s[stage]

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                times.append(time.perf_counter() - t0)

        self.replace(owner, name, timed)

    def restore(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()


def _time(fn: Callable[[], Any]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def measure_stages(seconds: float | None) -> tuple[dict[str, list[float]], float, float]:
    """Stage times [s] of one default sim, its simulated and its wall seconds."""
    cfg = load_config(None)
    scenario = load_scenario("paper")
    timers = Timers()
    frame_starts: list[float] = []
    in_loop = [False]  # the start-up's frames (first detection, survey) are not the loop's
    extra: list[tuple[float, float]] = []  # (when, how long) of the timing done here
    render = SyntheticScene.render

    def render_and_mark(self: SyntheticScene, *args: Any, **kwargs: Any):
        if in_loop[0]:
            frame_starts.append(time.perf_counter())
        return render(self, *args, **kwargs)

    timers.replace(SyntheticScene, "render", render_and_mark)
    timers.wrap(SyntheticScene, "render", "render")
    timers.wrap(Perception, "locate", "marker")
    timers.wrap(TrackingLoop, "_outer_step", "control (outer)")
    timers.wrap(TrackingLoop, "on_telemetry", "control (inner)")
    timers.wrap(link_host, "encode_message", "codec out")
    timers.wrap(link_host.LinkHost, "feed", "codec in")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            start, _, measure, close = headless_vision(cfg, scenario, Path(tmp))
            line = start.line

            def locate_then_extra(self: Perception, frame):
                result = locate(self, frame)
                # outside the frame's own work: moved out of "whole frame" below
                t0 = time.perf_counter()
                timers.s["path"].append(_time(lambda: self.check_path(frame.image, line)))
                img = frame.image
                timers.s["baseline GaussianBlur"].append(
                    _time(lambda: cv2.GaussianBlur(img, (5, 5), 0))
                )
                extra.append((time.perf_counter(), time.perf_counter() - t0))
                return result

            locate = timers.replace(Perception, "locate", locate_then_extra)  # the timed one
            in_loop[0] = True
            t0 = time.perf_counter()
            res = run_sim(cfg, scenario, duration_s=seconds, measure=measure, path=start.path)
            wall = time.perf_counter() - t0
            in_loop[0] = False
            close()
    finally:
        timers.restore()
    # whole frame: from one frame's render to the next, less the extra timing done here
    starts = np.array(frame_starts)
    gaps = np.diff(starts)
    ends = np.array([t for t, _ in extra])
    costs = np.array([c for _, c in extra])
    for i in range(len(gaps)):
        inside = (ends > starts[i]) & (ends <= starts[i + 1])
        gaps[i] -= costs[inside].sum()
    timers.s["whole frame"] = list(gaps)
    return dict(timers.s), res.sim_time_s, wall


def table(stages: dict[str, list[float]]) -> list[dict[str, float | str | int]]:
    base = float(np.median(stages["baseline GaussianBlur"]))
    rows = []
    for name in STAGES:
        t = np.array(stages.get(name, []))
        if not len(t):
            continue
        med = float(np.median(t))
        rows.append(
            {
                "stage": name,
                "calls": len(t),
                "median_ms": med * 1e3,
                "p99_ms": float(np.percentile(t, 99)) * 1e3,
                "x_baseline": med / base,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=None, help="sim time (default: scenario)")
    ap.add_argument("--out", type=Path, default=None, help="write results.json here")
    args = ap.parse_args()
    stages, sim_s, wall_s = measure_stages(args.seconds)
    rows = table(stages)
    frames = len(stages["whole frame"]) + 1
    print(
        f"stages of the default sim, paper scenario: {sim_s:.2f} s simulated, {frames} frames,"
        f" {wall_s:.2f} s wall with the timers and the extra path checks"
        f" ({sim_s / wall_s:.2f}× real time; bench_sim.py times the sim alone)"
    )
    print(f"{'stage':24s}{'calls':>7s}{'median ms':>11s}{'p99 ms':>9s}{'× baseline':>12s}")
    for r in rows:
        print(
            f"{r['stage']:24s}{r['calls']:7d}{r['median_ms']:11.3f}{r['p99_ms']:9.3f}"
            f"{r['x_baseline']:12.2f}"
        )
    print("(× baseline: median / median 5x5 GaussianBlur of the same frames, same run)")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        out = {"sim_s": sim_s, "wall_s": wall_s, "frames": frames, "rows": rows}
        (args.out / "results.json").write_text(json.dumps(out, indent=1))
        print(f"results.json in {args.out}")


if __name__ == "__main__":
    main()
