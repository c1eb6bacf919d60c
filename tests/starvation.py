"""When a live run was starved of the CPU, for the end-to-end tests that score tracking.

The tracking promise is for a loop that gets the CPU on time. With both cores busy beside
the suite (scripts/stress-suite) a run's torque loop was seen to go 170-480 ms without a
wheel-speed sample, the board holding its last torque meanwhile, and frames to reach the
loop 270 ms late: the robot is knocked off the path, and no controller tracks through that.
A real board's 100 ms watchdog would have stopped such a run; the end-to-end tests relax
the limits so that most runs complete, and the run reports the longest gap (summary
timing.max_tick_gap_ms), the latest frame (max_frame_latency_ms) and the link's round trip
(link.rtt_p99_ms). A run starved beyond STARVED_MS (ticks, frames beyond the camera's
latency, or commands on their way to the board), or ended by a timing stop, is
not scored, only checked safe, and is tried again; if every attempt was starved the test is
skipped with the figures, except in CI, where a skip would hide it.
"""

from __future__ import annotations

import os

import pytest

STARVED_MS = 100.0
TIMING_STOPS = {
    "telemetry_stale",
    "camera_stalled",
    "marker_lost",
    "board_disarmed",
    "link_lagging",
}
ATTEMPTS = 3


def starved(summary: dict, camera_latency_ms: float) -> str:
    """Why a run was starved of the CPU, or "" when it was not."""
    t = summary["timing"]
    if summary["stop_reason"] in TIMING_STOPS:
        return f"{summary['stop_reason']} ({summary.get('stop_detail') or 'timing'})"
    if t["max_tick_gap_ms"] > STARVED_MS:
        return f"torque loop {t['max_tick_gap_ms']:.0f} ms without a sample"
    if t["max_frame_latency_ms"] > camera_latency_ms + STARVED_MS:
        return f"a frame {t['max_frame_latency_ms']:.0f} ms after its exposure"
    rtt = summary.get("link", {}).get("rtt_p99_ms")
    if rtt is not None and rtt > STARVED_MS:
        # the board applied torques that long after they were sent: QEMU's USART model
        # carries 3-30 KB/s on a busy host, and a stress run saw p99 498 ms (p50 47 ms,
        # against 13 / 4 ms unloaded); the inner loop turns unstable on such a delay, the
        # robot spins up and the plausibility check stops it at 49 rad/s, rightly
        return f"commands reached the board {rtt:.0f} ms after they were sent (p99)"
    return ""


def assert_ended_well(run, summary: dict, camera_latency_ms: float, out) -> None:
    """A run on time lasted its duration and exited 0; a starved one may have been stopped
    by a safety limit (exit 5), never anything else."""
    if not starved(summary, camera_latency_ms):
        assert run.returncode == 0, (run.stderr, summary["timing"], summary["link"], str(out))
        assert summary["stop_reason"] == "duration"
    else:
        assert run.returncode in (0, 5), run.stderr  # done, or a safety stop: never a crash


def first_on_time(run_once, camera_latency_ms: float):
    """``run_once(k)`` for k = 0, 1, … until a run was not starved (its summary is the
    first of what ``run_once`` returns, or the whole of it); then (k, what it returned).
    Every attempt starved: give_up."""
    whys = []
    for k in range(ATTEMPTS):
        got = run_once(k)
        why = starved(got[0] if isinstance(got, tuple) else got, camera_latency_ms)
        if not why:
            return k, got
        whys.append(why)
    give_up(whys)
    raise AssertionError("unreachable: give_up skips or fails")


def give_up(whys: list[str]) -> None:
    """Every attempt was starved: skip with the figures, or fail in CI."""
    why = (
        f"the machine starved all {len(whys)} runs ({'; '.join(whys)}): tracking is "
        "promised for a loop that gets the CPU on time"
    )
    if os.environ.get("CI"):
        pytest.fail(why)
    pytest.skip(why)
