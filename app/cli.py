"""The `wmrtrack` command. Each sub-command lives in its own module ``wmrtrack.app.cmd_*``
exposing ``register(subparsers)``, which adds a parser whose ``func(args) -> int`` runs it."""

from __future__ import annotations

import argparse
import importlib
import sys

from wmrtrack.app.errors import UserError

# sub-command modules, in the order `wmrtrack --help` lists them
COMMAND_MODULES = (
    "cmd_sim",
    "cmd_run",
    "cmd_replay",
    "cmd_calibrate",
    "cmd_detect",
    "cmd_link",
    "cmd_config",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmrtrack",
        description="Camera-in-the-loop path tracking for a two-wheeled mobile robot.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"wmrtrack.app.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"wmrtrack.app.{name}":
                continue  # not built yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"wmrtrack {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"wmrtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
