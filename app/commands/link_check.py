"""`wmrtrack link-check`: talk to a board without a robot.

It opens a port, says hello, arms nothing, and reports versions, round-trip times and the
telemetry rate. With ``--torque-test NM`` it then does the first wiring check of a robot
(wheels off the floor): it arms, applies +NM to each wheel in turn for 0.3 s, checks that
that wheel's speed answers with the right sign, and disarms; a wrong sign or no motion is
exit 5.
"""

from __future__ import annotations

import argparse
import os
import time

from wmrtrack.app.config import Range, ranged
from wmrtrack.app.errors import UserError
from wmrtrack.drivers.link_host import LinkHealth, percentile
from wmrtrack.drivers.protocol import FaultBits, fault_names
from wmrtrack.drivers.serial_link import (
    LinkUnavailable,
    NotASerialPort,
    SerialLink,
)

# ranges of the options: a measurement that ends, at a rate the link can carry
SECONDS_RANGE = Range(0.0, 3600.0, "s", open_lo=True)
RATE_RANGE = Range(1.0, 2000.0, "Hz")
BAUD_RANGE = Range(300, 20_000_000, "baud")
TORQUE_TEST_RANGE = Range(0.0, 10.0, "N·m", open_lo=True)  # up to the board's hardware maximum

TORQUE_TEST_S = 0.3  # [s] each wheel's push
TORQUE_PAUSE_S = 0.3  # [s] zero torque between the wheels and at the end
MIN_MOTION_RADPS = 0.5  # [rad/s] a speed change smaller than this is "no motion"
WRONG_WIRING = 5  # exit code of a failed torque test
# [s] a torque refused on stale telemetry is retried this long (the board's own watchdog
# ends the push at 100 ms whatever the host does)
STALE_TOLERANCE_S = 0.08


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
    c.add_argument(
        "--torque-test",
        metavar="NM",
        type=ranged(TORQUE_TEST_RANGE),
        help=f"then arm and push each wheel with +NM for {TORQUE_TEST_S} s, checking the sign "
        f"of its speed (wheels off the floor!), {TORQUE_TEST_RANGE}; exit 5 on a wrong sign or "
        "no motion",
    )
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not os.path.exists(args.port):
        raise UserError(f"no such port: {args.port}", exit_code=4)
    link = SerialLink(args.port, baudrate=args.baud)
    try:
        link.open()
    except NotASerialPort as exc:
        raise UserError(str(exc)) from None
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
        _report(args, rtts, h)
        if args.torque_test is not None:
            torque_test(link, args.torque_test)
    finally:
        link.close()
    return 0


def _report(args: argparse.Namespace, rtts: list[float], h: LinkHealth) -> None:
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


def _push(link: SerialLink, tau_r_nm: float, tau_l_nm: float, seconds: float) -> None:
    """Send this torque every telemetry period for ``seconds``; UserError if it is refused
    for longer than a moment of stale telemetry (a busy laptop), or for any other reason."""
    period_s = 0.005
    start = last_sent = time.monotonic()
    k = 0
    while (now := time.monotonic()) < start + seconds:
        k += 1
        if link.send_torque(tau_r_nm, tau_l_nm):
            last_sent = now
        else:
            why = link.health().refusal
            if "stale" not in why or now - last_sent > STALE_TOLERANCE_S:
                link.stop()
                raise UserError(f"torque test stopped: {why}", exit_code=WRONG_WIRING)
        time.sleep(max(0.0, start + k * period_s - now))


def torque_test(link: SerialLink, torque_nm: float) -> None:
    """+torque_nm on each wheel in turn; the wheel must speed up forward (docs/firmware.md,
    "First power-on"). Always ends with zero torque and DISARM."""
    link.clear_fault()  # the reset report, or a fault of an earlier session
    link.arm()
    # an ARM that never left (a write that timed out and reopened the port) is asked again;
    # one the board refused is not
    for _ in range(4):
        if link.wait_for(lambda: link.health().armed, 0.5):
            break
        if "call arm()" in link.health().refusal:
            link.clear_fault()
            link.arm()
    if not link.health().armed:
        raise UserError(
            f"torque test: the board did not arm ({link.health().refusal})", exit_code=WRONG_WIRING
        )
    bad = []
    try:
        for wheel in ("right", "left"):
            before = link.telemetry()
            tau = (torque_nm, 0.0) if wheel == "right" else (0.0, torque_nm)
            _push(link, *tau, TORQUE_TEST_S)
            after = link.telemetry()
            d_right = after.right_radps - before.right_radps
            d_left = after.left_radps - before.left_radps
            d = d_right if wheel == "right" else d_left
            verdict = "ok"
            if abs(d) < MIN_MOTION_RADPS:
                verdict = "NO MOTION"
            elif d < 0.0:
                verdict = "WRONG SIGN"
            print(
                f"torque test {wheel:5s} +{torque_nm:.2f} N·m for {TORQUE_TEST_S:.1f} s: "
                f"right wheel {d_right:+.2f} rad/s, left wheel {d_left:+.2f} rad/s  {verdict}"
            )
            if verdict != "ok":
                bad.append(f"{wheel} wheel {verdict.lower()} ({d:+.2f} rad/s)")
            _push(link, 0.0, 0.0, TORQUE_PAUSE_S)
    finally:
        link.stop()
    if bad:
        raise UserError(
            "torque test failed: " + ", ".join(bad) + "; check the motor and encoder wiring "
            "and their signs (docs/firmware.md)",
            exit_code=WRONG_WIRING,
        )
    print("torque test ok: both wheels turn forward under positive torque")
