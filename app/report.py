"""End-of-run outputs shared by every mode: summary.json, plots/, recording.rrd, and the
one-screen text summary."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    path = Path(out) / "summary.json"
    path.write_text(json.dumps(_clean(summary), indent=2) + "\n", encoding="utf-8")
    return path


def text_summary(summary: dict[str, Any]) -> str:
    """A one-screen human summary of summary.json."""
    e = summary.get("errors_after_settle") or {}

    def f(v: Any, unit: str = "", nd: int = 2) -> str:
        return "—" if v is None else f"{v:.{nd}f}{unit}"

    where = summary.get("scenario") or summary.get("source") or summary.get("port")
    lines = [
        f"mode {summary.get('mode')}  ({where})  camera {summary.get('camera', '—')}  "
        f"stop: {summary.get('stop_reason')}",
        f"simulated {f(summary.get('sim_time_s'), ' s', 1)} in {f(summary.get('wall_s'), ' s')}"
        f"  ({f(summary.get('realtime_factor'), '× real time', 1)})"
        if summary.get("mode") == "sim"
        else f"ran {f(summary.get('wall_s'), ' s')}",
        f"settled after {f(summary.get('settle_s'), ' s')}   cross-track RMS "
        f"{f(summary.get('cross_track_rms_mm'), ' mm', 3)} (max "
        f"{f(summary.get('cross_track_max_mm'), ' mm', 3)})",
        f"after settle: e1 RMS {f(e.get('e1_rms_mm'), ' mm', 3)}  e2 RMS "
        f"{f(e.get('e2_rms_mm'), ' mm', 3)}  e3 max {f(e.get('e3_max_deg'), '°', 2)}",
        f"steady e3 on the arc {f(summary.get('e3_steady_on_arc_deg'), '°')} "
        f"(asin(d/R) = {f(summary.get('e3_expected_on_arc_deg'), '°')})",
        f"peaks: v {f(summary.get('v_max_mps'), ' m/s', 3)}  "
        f"ω {f(summary.get('omega_max_radps'), ' rad/s')}  "
        f"τ {f(summary.get('tau_max_nm'), ' N·m', 3)}",
    ]
    return "\n".join(lines)


class Progress:
    """Progress on stderr, shown only once a run has taken longer than a second."""

    def __init__(self, label: str, quiet: bool, unit: str | None = "s") -> None:
        self.label = label
        self.quiet = quiet
        self.unit = unit  # of done and total; None: the label says them
        self._start = time.perf_counter()
        self._shown = False
        self._last = 0.0

    def __call__(self, done: float, total: float) -> None:
        now = time.perf_counter()
        tty = sys.stderr.isatty()
        if self.quiet or now - self._start < 1.0 or now - self._last < (0.25 if tty else 5.0):
            return
        self._last = now
        self._shown = True
        pct = 100.0 * min(done / total, 1.0) if total > 0 else 0.0
        end = "\r" if tty else "\n"
        counts = "" if self.unit is None else f"  ({done:.1f} / {total:.1f} {self.unit})"
        print(f"{self.label}: {pct:5.1f}%{counts}", end=end, file=sys.stderr)

    def finish(self) -> None:
        if self._shown and sys.stderr.isatty():
            print(file=sys.stderr)


def write_outputs(
    out: Path,
    summary: dict[str, Any],
    cols: dict,
    path,
    d_m: float,
    *,
    half_axle_m: float,
    plots: bool = True,
    rec=None,
    streamed: bool = False,
    latency_s: dict[str, list[float]] | None = None,
) -> list[Path]:
    """summary.json, plots/ and the run's series in recording.rrd; returns what was written.

    ``rec`` is an already open rerun stream (a live run logs images into it as it goes);
    without one, ``out/recording.rrd`` is opened here. ``streamed``: the series went into
    ``rec`` during the run (viz.SeriesStream), so only what needs the whole run is added.
    ``latency_s``: each frame's latency stages (sim and run), drawn as the latency chain.
    """
    from wmrtrack.app import viz

    written = [write_summary(out, summary), Path(out) / "log.csv"]
    if plots and len(cols["t_s"]):
        from wmrtrack.app.plots import write_plots

        write_plots(cols, path, Path(out) / "plots", d_m)
        written.append(Path(out) / "plots")
    if rec is None:
        rec = viz.open_recording(Path(out) / "recording.rrd", floor_xy_m=path.points_m)
    if streamed:
        viz.log_run_end(rec, cols, path, latency_s=latency_s)
    else:
        viz.log_run_columns(rec, cols, path, d_m=d_m, half_axle_m=half_axle_m, latency_s=latency_s)
    viz.close(rec)
    written.append(Path(out) / "recording.rrd")
    return written
