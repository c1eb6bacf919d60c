"""The `wmrtrack` command. Each sub-command lives in its own module
``wmrtrack.app.commands.*`` exposing ``register(subparsers)``, which adds a parser whose
``func(args) -> int`` runs it."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from types import FrameType
from typing import Any, NoReturn

from wmrtrack.app.errors import UserError
from wmrtrack.app.version import program_version

# sub-command modules, in the order `wmrtrack --help` lists them
COMMAND_MODULES = (
    "sim",
    "sweep",
    "run",
    "replay",
    "identify",
    "calibrate",
    "detect",
    "emulate",
    "link_check",
    "config",
    "print_target",
)


class OneLineParser(argparse.ArgumentParser):
    """Usage errors on one line, like every other error of the command (exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    # sub-command parsers are made with the parent's class, so every level is one-line
    parser = OneLineParser(
        prog="wmrtrack",
        description="Camera-in-the-loop path tracking for a two-wheeled mobile robot.",
    )
    parser.add_argument("--version", action="version", version=f"wmrtrack {program_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"wmrtrack.app.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        # a usage error (2, already printed on one line) or --help/--version (0): returned
        # like every other exit code, so in-process callers see it the same way
        return exc.code if isinstance(exc.code, int) else 2
    old_term = _terminate_like_ctrl_c()
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"wmrtrack {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        # A file-system refusal about a path the user gave (a name longer than NAME_MAX or
        # PATH_MAX, a component that is a file, a loop of symlinks): Path.exists() and
        # is_dir() raise these instead of answering False, in dozens of input and output
        # checks. It is the user's to fix, like a missing file: one line, exit 2. An OSError
        # without a path (a socket, a device) is not this and still shows where it came from.
        if exc.filename is None:
            raise
        print(
            f"wmrtrack {args.command}: error: {_short_path(exc.filename)}: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"wmrtrack {args.command}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"wmrtrack {args.command}: terminated", file=sys.stderr)
        return 143
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _short_path(name: object, limit: int = 120) -> str:
    """A path for an error line: a 5000-character name is shown by its ends."""
    text = os.fsdecode(name) if isinstance(name, (str, bytes, os.PathLike)) else str(name)
    if len(text) <= limit:
        return text
    half = (limit - 1) // 2
    return f"{text[:half]}…{text[-half:]}"


class Terminated(BaseException):
    """SIGTERM outside a live run: unwind (closing files, removing a half-written output
    folder) like Ctrl-C does, instead of dying where the process stands."""


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


def _terminate_like_ctrl_c() -> Any:
    """Install the SIGTERM handler (main thread only); returns the one it replaced. A live
    run installs its own for the time it drives (app/live.py): there a signal must never
    raise into a serial write."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


if __name__ == "__main__":
    sys.exit(main())
