"""The board's 100 ms watchdog timed on the board's own clock, best of a few trials.

What is promised: the board zeroes the torque no sooner than 100 ms after the last TORQUE
reached it, and within one telemetry period more (the watchdog is checked once a period).
Timed by the board's clock (each report's ``board_time_us``): the echo of the last TORQUE
(the first report whose ``last_seq`` is it) comes at most one period after the board had
it, so in board time the zero comes 100 ms − one period to 100 ms + one period after the
echo. Host threads (the reader, the test) do not enter these figures.

The stand-ins for the board (the Python board's thread, QEMU) are not real-time: with both
cores busy a thread was seen to sleep 40 ms past its time at the 99.9th percentile and over
200 ms at worst (a 5 ms sleep, three threads, two busy loops, this machine). A late board
zeroes late, and no test of a stand-in can tell that from a slow watchdog in one trial. So
the trial is repeated: every trial must zero, never early, and latch the WATCHDOG fault;
the upper bound must hold in at least one of ``TRIALS``. A watchdog set to 150 ms, or one
that never fires, fails every trial.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import pytest

from wmrtrack.drivers.protocol import BoardState, FaultBits, TelemetryMsg
from wmrtrack.drivers.serial_link import SerialLink

TELEMETRY_PERIOD_S = 1.0 / 200.0
WATCHDOG_S = 0.1
TRIALS = 3
STATE_WAIT_S = 3.0  # [s] waiting for a state the test expects: returns as soon as it holds


@dataclass(frozen=True)
class WatchdogTrial:
    zero_after_echo_s: float  # board time: first zero report − echo of the last TORQUE
    zero_after_send_s: float  # host time: zero report seen − last TORQUE written (for the print)


def run_torque(link: SerialLink, seconds: float, tau: float = 0.2) -> float:
    """Torque at 200 Hz for ``seconds``; the host time of the last one that went out."""
    t_end = time.monotonic() + seconds
    last = 0.0
    while time.monotonic() < t_end:
        if link.send_torque(tau, tau):
            last = time.monotonic()
        time.sleep(TELEMETRY_PERIOD_S)
    return last


def watchdog_trial(link: SerialLink, tau: float = 0.2) -> WatchdogTrial:
    """Arm, send torque at 200 Hz for 0.3 s, stop sending; the watchdog's timing. Asserts
    what scheduling cannot excuse: the torque was applied, it went to zero, the fault."""
    reports: list[tuple[TelemetryMsg, float]] = []
    on_telemetry = link.host._on_telemetry

    def tap(msg: TelemetryMsg, now: float) -> None:
        reports.append((msg, now))
        on_telemetry(msg, now)

    link.clear_fault()
    link.arm()
    assert link.wait_for(lambda: link.health().armed, STATE_WAIT_S)
    link.host._on_telemetry = tap
    try:
        t_last = run_torque(link, 0.3, tau)
        last_seq = (link.host._tx_seq - 1) & 0xFFFF

        def zero_seen() -> bool:
            tel = link.host.board_telemetry()
            return tel.tau_right_nm == 0.0 and tel.tau_left_nm == 0.0

        assert link.wait_for(zero_seen, STATE_WAIT_S)
        # the reader may deliver the zero report a moment after board_telemetry() shows it
        assert link.wait_for(lambda: any(m.tau_right_nm == 0.0 for m, _ in reports), 1.0)
    finally:
        link.host._on_telemetry = on_telemetry
    # the board applied the torque (asked of the reports: a late host finds it zeroed)
    assert any(m.tau_right_nm == pytest.approx(tau, rel=1e-6) for m, _ in reports)
    i_echo = next(i for i, (m, _) in enumerate(reports) if m.last_seq == last_seq)
    echo = reports[i_echo][0]
    zero, t_zero = next((m, t) for m, t in reports[i_echo:] if m.tau_right_nm == 0.0)
    h = link.health()
    assert h.board_state is BoardState.FAULT and h.faults & FaultBits.WATCHDOG
    dt_us = (zero.board_time_us - echo.board_time_us) & 0xFFFFFFFF
    return WatchdogTrial(dt_us * 1e-6, t_zero - t_last)


def assert_watchdog_timing(link: SerialLink, allowance_s: float, label: str) -> None:
    """See the module docstring; ``allowance_s``: the stand-in's own share (its tick)."""
    upper = WATCHDOG_S + TELEMETRY_PERIOD_S + allowance_s
    trials = []
    for _ in range(TRIALS):
        tr = watchdog_trial(link)
        trials.append(tr)
        print(
            f"{label}: zero torque {tr.zero_after_echo_s * 1e3:.1f} ms after the echo of the "
            f"last TORQUE (board clock), {tr.zero_after_send_s * 1e3:.1f} ms after it was sent"
        )
        # never early, in any trial: scheduling only makes things late
        assert tr.zero_after_echo_s >= WATCHDOG_S - TELEMETRY_PERIOD_S - 1e-4
        if tr.zero_after_echo_s <= upper:
            return
    figures = ", ".join(f"{t.zero_after_echo_s * 1e3:.1f}" for t in trials)
    pytest.fail(f"{label}: zero torque {figures} ms after the echo, none ≤ {upper * 1e3:.1f} ms")
