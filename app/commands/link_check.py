"""`wmrtrack link-check`: talk to a board without a robot.

It opens a port, says hello, arms nothing, and reports versions, round-trip times and the
telemetry rate.
"""

from __future__ import annotations

import argparse
import os
import time

from wmrtrack.app.config import Range, ranged
from wmrtrack.app.errors import UserError
from wmrtrack.drivers.link_host import percentile
from wmrtrack.drivers.protocol import FaultBits, fault_names
from wmrtrack.drivers.serial_link import LinkUnavailable, SerialLink

# ranges of the options: a measurement that ends, at a rate the link can carry
SECONDS_RANGE = Range(0.0, 3600.0, "s", open_lo=True)
RATE_RANGE = Range(1.0, 2000.0, "Hz")
BAUD_RANGE = Range(300, 20_000_000, "baud")


def register(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("link-check", help="talk to a board: versions, RTT, telemetry rate")
    c.add_argument("--port", required=True, help="serial port, e.g. /dev/serial/by-id/usb-...")
    c.add_argument(
        "--baud",
        type=ranged(BAUD_RANGE, int),
        default=921_600,
        help=f"baud rate (ignored by USB CDC), {BAUD_RANGE}",
    )
    c.add_argument(
        "--seconds",
        type=ranged(SECONDS_RANGE),
        default=2.0,
        help=f"how long to measure, {SECONDS_RANGE}",
    )
    c.add_argument(
        "--rate-hz",
        type=ranged(RATE_RANGE),
        default=200.0,
        help=f"heartbeat rate while measuring, {RATE_RANGE}",
    )
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not os.path.exists(args.port):
        raise UserError(f"no such port: {args.port}", exit_code=4)
    link = SerialLink(args.port, baudrate=args.baud)
    try:
        link.open()
    except LinkUnavailable as exc:
        raise UserError(str(exc), exit_code=4) from None
    try:
        try:
            v = link.hello()
        except LinkUnavailable as exc:
            raise UserError(str(exc), exit_code=4) from None
        print(f"port        {args.port} -> {link.resolved_port}")
        print(f"protocol    v{v.protocol_version}")
        print(f"firmware    {v.fw_major}.{v.fw_minor}.{v.fw_patch}  board id 0x{v.board_id:08x}")
        period_s = 1.0 / args.rate_hz
        start = time.monotonic()
        before = len(link.host.rtt_samples())
        k = 0
        while (now := time.monotonic()) < start + args.seconds:
            k += 1
            link.host.heartbeat()
            time.sleep(max(0.0, start + k * period_s - now))
        time.sleep(0.05)  # the last echoes
        rtts = sorted(link.host.rtt_samples()[before:])
        h = link.health()
    finally:
        link.close()
    if rtts:
        ms = [r * 1e3 for r in rtts]
        print(
            f"rtt         p50 {percentile(ms, 50):.2f} ms  p90 {percentile(ms, 90):.2f} ms  "
            f"p99 {percentile(ms, 99):.2f} ms  max {ms[-1]:.2f} ms  ({len(ms)} samples, "
            "send -> echo in telemetry)"
        )
    else:
        print("rtt         no echoes received")
    print(f"telemetry   {h.telemetry_rate_hz:.1f} Hz")
    state = h.board_state.name if h.board_state is not None else "unknown"
    faults = fault_names(h.faults)
    print(f"board       {state}, faults {faults}, board rx errors {h.board_rx_errors}")
    if h.faults & FaultBits.RESET:
        print("reset       the board reports a start since its faults were last cleared")
    print(f"host        bad frames {h.bad_frames}, lost frames {h.lost_frames}")
    if not rtts or h.telemetry_rate_hz <= 0.0:
        raise UserError("the board answered HELLO but sent no telemetry", exit_code=4)
    return 0
