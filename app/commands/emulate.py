"""`wmrtrack emulate`: the emulated STM32 board and simulated robot on a pseudo-terminal.

It serves the board (or stdin/stdout) on wall time, so any serial client -- `wmrtrack run`,
`link-check`, a terminal program -- can talk to it as to a real board. With `--firmware` the
board is the C firmware's hw=sim build running in QEMU instead of the Python board
(drivers/sim/qemu_board.py): its own robot dynamics, its pose republished on --pose-socket.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from wmrtrack.app.config import RANGES, Range, add_config_arguments, load_config, ranged
from wmrtrack.app.errors import UserError
from wmrtrack.app.sim.loop import board_config, plant_config
from wmrtrack.control.types import Pose
from wmrtrack.drivers.protocol import fault_names
from wmrtrack.drivers.sim.board_server import BoardServer, LinkPathError, check_link_path
from wmrtrack.drivers.sim.plant import RobotPlant

WATCHDOG_MS_RANGE = Range(1.0, 10_000.0, "ms")


def register(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("emulate", help="serve the emulated STM32 board + simulated robot")
    where = e.add_mutually_exclusive_group()
    where.add_argument(
        "--pty", action="store_true", help="on a new pseudo-terminal (the default); prints its path"
    )
    where.add_argument("--stdio", action="store_true", help="on stdin/stdout instead of a pty")
    e.add_argument("--link", metavar="PATH", help="also keep a symlink to the pty at PATH")
    # the simulated robot and its board come from the config ([sim], [rates]) like `sim`'s;
    # the options below override single values of it
    add_config_arguments(e)
    e.add_argument(
        "--seed", type=ranged(RANGES["sim.seed"], int), help="seed of the noise (sim.seed)"
    )
    e.add_argument(
        "--noise-radps",
        type=ranged(RANGES["sim.telemetry_noise_radps"]),
        help=f"wheel-speed noise std-dev, {RANGES['sim.telemetry_noise_radps']}",
    )
    e.add_argument(
        "--telemetry-hz",
        type=ranged(RANGES["rates.telemetry_hz"]),
        help=f"telemetry rate, {RANGES['rates.telemetry_hz']} (rates.telemetry_hz)",
    )
    e.add_argument(
        "--watchdog-ms",
        type=ranged(WATCHDOG_MS_RANGE),
        default=100.0,
        help=f"torque watchdog, {WATCHDOG_MS_RANGE}",
    )
    e.add_argument(
        "--torque-limit-nm",
        type=ranged(RANGES["sim.motor_torque_max_nm"]),
        help=f"torque clamp per wheel, {RANGES['sim.motor_torque_max_nm']} "
        "(sim.motor_torque_max_nm)",
    )
    e.add_argument(
        "--firmware",
        nargs="?",
        const="",
        metavar="ELF",
        help="serve the C firmware's hw=sim build in QEMU instead of the Python board "
        "(default image firmware/build/sim.elf; `make -C firmware` builds it)",
    )
    e.add_argument("--scenario", help="start the robot where this scenario starts it")
    e.add_argument(
        "--pose-socket",
        metavar="PATH",
        help="publish the simulated robot's true pose to this UNIX socket "
        "(for `wmrtrack run --camera synthetic`)",
    )
    e.set_defaults(func=run)


# options of the Python board that the firmware does not take (it has its own defaults,
# and a host changes them with PARAM_SET)
_PYTHON_BOARD_ONLY = ("seed", "noise_radps", "telemetry_hz", "torque_limit_nm")


def _restore(handlers: dict) -> None:
    for sig, handler in handlers.items():
        signal.signal(sig, handler)


def _stdio_fds() -> tuple[int, int]:
    """The link's (read, write) descriptors for --stdio. Python sets sys.stdin/stdout to
    None when fd 0 or 1 was closed at start (`wmrtrack emulate --stdio >&-`): an
    AttributeError traceback before."""
    fds = []
    for name, stream in (("stdin", sys.stdin), ("stdout", sys.stdout)):
        try:
            fd = stream.fileno()
            os.fstat(fd)
        except (AttributeError, OSError, ValueError):
            raise UserError(f"--stdio needs an open {name}; it is closed") from None
        fds.append(fd)
    return fds[0], fds[1]


def run(args: argparse.Namespace) -> int:
    if args.stdio and args.link:
        raise UserError("--link needs a pty; drop --stdio")
    if args.firmware is not None:
        return run_firmware(args)
    over = list(args.overrides)
    if args.seed is not None:
        over.append(f"sim.seed={args.seed}")
    if args.noise_radps is not None:
        over.append(f"sim.telemetry_noise_radps={args.noise_radps!r}")
    if args.telemetry_hz is not None:
        over.append(f"rates.telemetry_hz={args.telemetry_hz!r}")
    if args.torque_limit_nm is not None:
        over.append(f"sim.motor_torque_max_nm={args.torque_limit_nm!r}")
    cfg = load_config(args.config, over)
    config = dataclasses.replace(board_config(cfg), watchdog_s=args.watchdog_ms * 1e-3)
    start = Pose(0.0, 0.0, 0.0)
    if args.scenario:
        from wmrtrack.app.sim.scenario import load_scenario

        start = load_scenario(args.scenario).start_pose(cfg.robot.point_offset_m)
    plant = RobotPlant(plant_config(cfg), start)
    on_advance = None
    if args.link:
        try:
            check_link_path(args.link)  # --link replaces only a stale symlink to a pty
        except LinkPathError as exc:
            raise UserError(f"--link {exc}") from None
    if args.pose_socket:
        from wmrtrack.drivers.sim.pose_channel import PoseChannelError, PosePublisher

        try:
            publisher = PosePublisher(args.pose_socket)
        except PoseChannelError as exc:
            raise UserError(f"--pose-socket {exc}") from None

        def on_advance(t_s: float, p: RobotPlant) -> None:
            publisher.publish(t_s, p.pose, p.twist)

    fds = _stdio_fds() if args.stdio else None
    server = BoardServer(
        plant,
        config,
        link_path=args.link,
        fds=fds,
        seed=cfg.sim.seed,
        telemetry_noise_radps=cfg.sim.telemetry_noise_radps,
        on_advance=on_advance,
    )
    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    # Ctrl-C and SIGTERM only set the flag: a KeyboardInterrupt raised into the middle of
    # starting or stopping the board (a QMP exchange, a pty being opened) could leave it half
    # done; the loop below sees the flag within 50 ms
    old = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.start()
    except LinkPathError as exc:  # --link changed since the check above
        _restore(old)
        raise UserError(f"--link {exc}") from None
    except OSError as exc:
        _restore(old)
        raise UserError(f"cannot create the pseudo-terminal: {exc}", exit_code=4) from None
    try:
        if not args.stdio:
            print(server.path, flush=True)
            print(
                f"emulated board on {server.device_path}; Ctrl-C or SIGTERM to stop",
                file=sys.stderr,
                flush=True,
            )
        # 50 ms: a signal or the end of --stdio input ends the command at once
        while not stop.wait(0.05) and not server.input_closed.is_set():
            pass
    except KeyboardInterrupt:
        pass
    finally:
        _restore(old)
        server.stop()
    b = server.board
    print(
        f"emulate: stopped; state {b.state.name}, faults {fault_names(b.faults)}, "
        f"rx errors {b.rx_errors}",
        file=sys.stderr,
    )
    return 0


def run_firmware(args: argparse.Namespace) -> int:
    """`emulate --firmware`: QEMU with the hw=sim image, its link pty printed like --pty."""
    from wmrtrack.control.types import Twist
    from wmrtrack.drivers.sim.qemu_board import SIM_ELF, QemuBoard, QemuError

    if args.stdio:
        raise UserError("--firmware serves on a pty; drop --stdio")
    for name in _PYTHON_BOARD_ONLY:
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            raise UserError(f"{flag} is an option of the Python board; the firmware has its own")
    if args.watchdog_ms != 100.0:
        raise UserError(
            "--watchdog-ms is an option of the Python board; the firmware's is a PARAM_SET"
        )
    if args.firmware:  # "" (the bare flag): the built-in image, which QEMU checks
        # the user's file: missing or not an ELF is bad input (2), not a board away (4)
        given = Path(args.firmware)
        if not given.is_file():
            raise UserError(
                f"--firmware {given}: {'not a file' if given.exists() else 'no such file'}"
            )
        with open(given, "rb") as fh:
            if fh.read(4) != b"\x7fELF":
                raise UserError(f"--firmware {given}: not an ELF file (build firmware/ first)")
    cfg = load_config(args.config, list(args.overrides))
    start = Pose(0.0, 0.0, 0.0)
    if args.scenario:
        from wmrtrack.app.sim.scenario import load_scenario

        start = load_scenario(args.scenario).start_pose(cfg.robot.point_offset_m)
    if args.link:
        try:
            check_link_path(args.link)
        except LinkPathError as exc:
            raise UserError(f"--link {exc}") from None
    on_pose = None
    if args.pose_socket:
        from wmrtrack.drivers.sim.pose_channel import PoseChannelError, PosePublisher

        try:
            publisher = PosePublisher(args.pose_socket)
        except PoseChannelError as exc:
            raise UserError(f"--pose-socket {exc}") from None

        def on_pose(t_s: float, x: float, y: float, phi: float, v: float, w: float) -> None:
            # dated on the host's monotonic clock, as the Python emulator does, so that the
            # synthetic camera in another process can look the pose up by its own time
            publisher.publish(t_s, Pose(x, y, phi), Twist(v, w))

    elf = args.firmware or str(SIM_ELF)
    board = QemuBoard(elf, start_pose=start, on_pose=on_pose)
    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    # Ctrl-C and SIGTERM only set the flag: a KeyboardInterrupt raised into the middle of
    # starting or stopping the board (a QMP exchange, a pty being opened) could leave it half
    # done; the loop below sees the flag within 50 ms
    old = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            board.start()
        except QemuError as exc:
            raise UserError(f"--firmware: {exc}", exit_code=4) from None
        path = board.link_path
        if args.link:
            os.symlink(board.link_path, args.link)
            path = args.link
        print(path, flush=True)
        print(
            f"firmware {elf} in QEMU on {board.link_path} (pose on {board.pose_path}); "
            "Ctrl-C or SIGTERM to stop",
            file=sys.stderr,
            flush=True,
        )
        while not stop.wait(0.05) and board.running():
            pass
    except KeyboardInterrupt:
        pass
    finally:
        _restore(old)
        crashed = not board.running() and not stop.is_set()
        board.stop()
        if args.link and os.path.islink(args.link):
            with contextlib.suppress(OSError):
                if os.readlink(args.link) == board.link_path:
                    os.unlink(args.link)
    if crashed:
        raise UserError("emulate: QEMU ended by itself", exit_code=4)
    print(
        f"emulate: stopped; QEMU ended by {board.stop_how}, {board.poses_received} poses read",
        file=sys.stderr,
    )
    return 0
