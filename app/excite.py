"""`--excite` of `sim` and `run`: the options, and the Excitation they describe."""

from __future__ import annotations

import argparse

from wmrtrack.app.config import Range, ranged
from wmrtrack.control.excitation import Excitation

EXCITE_SECONDS_RANGE = Range(1.0, 600.0, "s")
EXCITE_TORQUE_RANGE = Range(0.0, 10.0, "N·m", open_lo=True)
RADIUS_RANGE = Range(0.05, 10.0, "m")


def add_excite_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--excite",
        action="store_true",
        help="no path: hold P near its start and drive a multi-sine torque on top, "
        "recorded for `wmrtrack identify`",
    )
    p.add_argument(
        "--excite-seconds",
        type=ranged(EXCITE_SECONDS_RANGE),
        default=30.0,
        help=f"how long, {EXCITE_SECONDS_RANGE} (default 30)",
    )
    p.add_argument(
        "--excite-torque-nm",
        type=ranged(EXCITE_TORQUE_RANGE),
        default=0.3,
        help=f"peak excitation torque per wheel, {EXCITE_TORQUE_RANGE} (default 0.3)",
    )
    p.add_argument(
        "--radius-m",
        type=ranged(RADIUS_RANGE),
        default=0.5,
        help=f"stop (left_area) when P leaves this radius around its start, {RADIUS_RANGE} "
        "(default 0.5)",
    )


def excitation_from_args(args: argparse.Namespace, seed: int) -> Excitation | None:
    if not args.excite:
        return None
    return Excitation(args.excite_seconds, args.excite_torque_nm, args.radius_m, seed)
