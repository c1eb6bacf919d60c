"""Cost of the rerun viewer on the control path: a `wmrtrack sim` run (synthetic camera)
with no viewer, and streaming with ``--connect`` to a headless ``rerun --serve-web`` that
this benchmark starts and stops.

Timed inside the run (this process, the real code, methods wrapped):
- tick: ``TrackingLoop.on_telemetry``, one inner tick (torque law, supervisor, and its sink:
  the run log and the viewer's ``viz.SeriesStream`` buffer) [µs];
- frame log: ``CameraView.__call__``, per frame (image JPEG, overlays, floor samples and,
  every 0.2 s of run time, the streamed chunk), which a live run does on the camera's
  thread [ms];
- end: ``report.write_outputs``, after the run (summary, recording's end) [ms].

Ticks: median and p99 over all ticks of the repeats; frames: mean (every 2nd frame logs
an image, so the distribution is bimodal and its median meaningless) and p99; the end:
median. Ratios against the baseline (no viewer) measured in the same invocation, the
settings alternated (A B A B …) so that the other load on the machine falls on both.

    python benchmarks/bench_viewer.py [--seconds 6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from wmrtrack.app import camera_view, report
from wmrtrack.app.cli import main as wmrtrack
from wmrtrack.app.loop import TrackingLoop


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"rerun did not listen on {port} within {timeout_s} s")


class Timer:
    """Wraps a method so that each call's duration is appended to ``samples``."""

    def __init__(self) -> None:
        self.samples: list[float] = []

    def wrap(self, fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.samples.append(time.perf_counter() - t0)

        return timed


def run_once(out: Path, seconds: float, connect: str | None) -> dict[str, list[float]]:
    timers = {"tick": Timer(), "frame": Timer(), "end": Timer()}
    originals = (
        TrackingLoop.on_telemetry,
        camera_view.CameraView.__call__,
        report.write_outputs,
    )
    TrackingLoop.on_telemetry = timers["tick"].wrap(originals[0])
    camera_view.CameraView.__call__ = timers["frame"].wrap(originals[1])
    report.write_outputs = timers["end"].wrap(originals[2])
    try:
        argv = ["sim", "--seconds", str(seconds), "--out", str(out), "--quiet", "--no-plots"]
        if connect:
            argv += ["--connect", connect]
        rc = wmrtrack(argv)
        if rc != 0:
            raise RuntimeError(f"wmrtrack sim exited {rc}")
    finally:
        TrackingLoop.on_telemetry = originals[0]
        camera_view.CameraView.__call__ = originals[1]
        report.write_outputs = originals[2]
    return {k: t.samples for k, t in timers.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rerun", default=str(Path(sys.executable).parent / "rerun"))
    args = ap.parse_args()
    grpc, web = free_port(), free_port()
    server = subprocess.Popen(
        [
            args.rerun,
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--port",
            str(grpc),
            "--web-viewer-port",
            str(web),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # `rerun` is a wrapper around the binary: stop the group
    )
    settings = {"no viewer": None, "--connect serve-web": f"rerun+http://127.0.0.1:{grpc}/proxy"}
    samples: dict[str, dict[str, list[float]]] = {s: {} for s in settings}
    try:
        wait_port(grpc)
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(args.repeats):
                for k, (label, url) in enumerate(settings.items()):
                    got = run_once(Path(tmp) / f"r{r}s{k}", args.seconds, url)
                    for key, v in got.items():
                        samples[label].setdefault(key, []).extend(v)
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)

    def stat(label: str, key: str, q: float) -> float:
        return float(np.percentile(samples[label][key], q))

    base = "no viewer"
    print(
        f"viewer benchmark: `wmrtrack sim --seconds {args.seconds:g}` (synthetic camera), "
        f"{args.repeats} repeats alternated; baseline: {base}"
    )
    head = (
        f"{'setting':22} {'tick µs p50':>11} {'p99':>7} {'× base':>7} {'p99 ×':>6} "
        f"{'frame ms mean':>13} {'p99':>6} {'× base':>7} {'end ms':>7} {'ticks':>6}"
    )
    print(head)
    for label in settings:
        t50, t99 = stat(label, "tick", 50) * 1e6, stat(label, "tick", 99) * 1e6
        f_mean, f99 = float(np.mean(samples[label]["frame"])) * 1e3, stat(label, "frame", 99) * 1e3
        f_base = float(np.mean(samples[base]["frame"])) * 1e3
        end = statistics.median(samples[label]["end"]) * 1e3
        print(
            f"{label:22} {t50:11.1f} {t99:7.1f} {t50 / (stat(base, 'tick', 50) * 1e6):7.2f} "
            f"{t99 / (stat(base, 'tick', 99) * 1e6):6.2f} {f_mean:13.2f} {f99:6.2f} "
            f"{f_mean / f_base:7.2f} {end:7.1f} "
            f"{len(samples[label]['tick']) // args.repeats:6d}"
        )


if __name__ == "__main__":
    main()
