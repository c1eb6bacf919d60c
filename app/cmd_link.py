"""`wmrtrack emulate` and `wmrtrack link-check`: the STM32 link without and with a robot.

``emulate`` serves the emulated board and simulated robot on a pseudo-terminal (or on
stdin/stdout) on wall time, so any serial client can talk to it; ``link-check`` opens a
port, says hello, arms nothing, and reports versions, round-trip times and telemetry rate.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from types import FrameType

from wmrtrack.app.errors import UserError
from wmrtrack.control.types import Pose
from wmrtrack.drivers.board_server import BoardServer
from wmrtrack.drivers.emulated_board import BoardConfig
from wmrtrack.drivers.link_host import percentile
from wmrtrack.drivers.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.protocol import fault_names
from wmrtrack.drivers.serial_link import LinkUnavailable, SerialLink


def register(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("emulate", help="serve the emulated STM32 board + simulated robot")
    where = e.add_mutually_exclusive_group()
    where.add_argument(
        "--pty", action="store_true", help="on a new pseudo-terminal (the default); prints its path"
    )
    where.add_argument("--stdio", action="store_true", help="on stdin/stdout instead of a pty")
    e.add_argument("--link", metavar="PATH", help="also keep a symlink to the pty at PATH")
    e.add_argument("--seed", type=int, default=0, help="seed of the telemetry noise")
    e.add_argument("--noise-radps", type=float, default=0.0, help="wheel-speed noise std-dev")
    e.add_argument("--telemetry-hz", type=float, default=200.0, help="telemetry rate [Hz]")
    e.add_argument("--watchdog-ms", type=float, default=100.0, help="torque watchdog [ms]")
    e.add_argument("--torque-limit-nm", type=float, default=5.0, help="torque clamp per wheel")
    e.add_argument("--scenario", help="start the robot where this scenario starts it")
    e.add_argument(
        "--pose-socket",
        metavar="PATH",
        help="publish the simulated robot's true pose to this UNIX socket "
        "(for `wmrtrack run --camera synthetic`)",
    )
    e.set_defaults(func=run)

    c = sub.add_parser("link-check", help="talk to a board: versions, RTT, telemetry rate")
    c.add_argument("--port", required=True, help="serial port, e.g. /dev/serial/by-id/usb-...")
    c.add_argument("--baud", type=int, default=921_600, help="baud rate (ignored by USB CDC)")
    c.add_argument("--seconds", type=float, default=2.0, help="how long to measure")
    c.add_argument("--rate-hz", type=float, default=200.0, help="heartbeat rate while measuring")
    c.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.command == "emulate":
        return _emulate(args)
    return _link_check(args)


def _emulate(args: argparse.Namespace) -> int:
    if not (args.telemetry_hz > 0 and args.watchdog_ms > 0 and args.torque_limit_nm > 0):
        raise UserError("--telemetry-hz, --watchdog-ms and --torque-limit-nm must be > 0")
    if args.stdio and args.link:
        raise UserError("--link needs a pty; drop --stdio")
    config = BoardConfig(
        torque_limit_nm=args.torque_limit_nm,
        watchdog_s=args.watchdog_ms * 1e-3,
        telemetry_rate_hz=args.telemetry_hz,
    )
    start = Pose(0.0, 0.0, 0.0)
    if args.scenario:
        from wmrtrack.app.scenario import load_scenario

        start = load_scenario(args.scenario).start_pose(PlantConfig().params.point_offset_m)
    plant = RobotPlant(PlantConfig(), start)
    on_advance = None
    if args.pose_socket:
        from wmrtrack.drivers.pose_channel import PosePublisher

        publisher = PosePublisher(args.pose_socket)

        def on_advance(t_s: float, p: RobotPlant) -> None:
            publisher.publish(t_s, p.pose, p.twist)

    fds = (sys.stdin.fileno(), sys.stdout.fileno()) if args.stdio else None
    server = BoardServer(
        plant,
        config,
        link_path=args.link,
        fds=fds,
        seed=args.seed,
        telemetry_noise_radps=args.noise_radps,
        on_advance=on_advance,
    )
    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = signal.signal(signal.SIGTERM, _on_signal)
    try:
        server.start()
    except OSError as exc:
        raise UserError(f"cannot create the pseudo-terminal: {exc}", exit_code=4) from None
    try:
        if not args.stdio:
            print(server.path, flush=True)
            print(
                f"emulated board on {server.device_path}; Ctrl-C or SIGTERM to stop",
                file=sys.stderr,
                flush=True,
            )
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        server.stop()
    b = server.board
    print(
        f"emulate: stopped; state {b.state.name}, faults {fault_names(b.faults)}, "
        f"rx errors {b.rx_errors}",
        file=sys.stderr,
    )
    return 0


def _link_check(args: argparse.Namespace) -> int:
    if not args.seconds > 0 or not args.rate_hz > 0:
        raise UserError("--seconds and --rate-hz must be > 0")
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
    print(f"host        bad frames {h.bad_frames}, lost frames {h.lost_frames}")
    if not rtts or h.telemetry_rate_hz <= 0.0:
        raise UserError("the board answered HELLO but sent no telemetry", exit_code=4)
    return 0
