"""The `wmrtrack` command. Each sub-command lives in its own module
``wmrtrack.app.commands.*`` exposing ``register(subparsers)``, which adds a parser whose
``func(args) -> int`` runs it."""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import io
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
    original = sys.stdout
    # fd 1 closed at start (`wmrtrack config show >&-`) makes sys.stdout None
    sys.stdout = _GuardedOutput(original if original is not None else _ClosedOutput())
    try:
        code = _main(argv)
        sys.stdout.flush()  # here, not at exit, where a failure is a traceback-like warning
        return code
    except OutputError as exc:
        return _output_failed(exc)
    finally:
        if isinstance(sys.stdout, _GuardedOutput):
            sys.stdout = original


_NO_ROOM = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS})


class OutputError(OSError):
    """Standard output cannot be written: a full disk or /dev/full, a closed descriptor, a
    reader that went away (a broken pipe)."""


class _GuardedOutput:
    """sys.stdout for the command's time: a failed write or flush raises OutputError, so
    that it is told apart from a failed write to a file (which has no filename either)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise OutputError(exc.errno, exc.strerror) from None

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise OutputError(exc.errno, exc.strerror) from None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)  # fileno, isatty, encoding, buffer …


class _ClosedOutput(io.TextIOBase):
    """Standard output when fd 1 was closed at start: writing fails as on a closed fd."""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        raise OSError(errno.EBADF, "it is closed")


def _output_failed(exc: OSError) -> int:
    """One line on stderr, exit 2, instead of a traceback."""
    print(f"wmrtrack: error: cannot write the standard output: {exc.strerror}", file=sys.stderr)
    # what is still buffered for fd 1 would fail again when the interpreter exits
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.__stdout__.fileno())
    return 2


def _undecodable_argument(argv: list[str]) -> str | None:
    """The first argument that is not valid UTF-8 (a file name in another encoding, which
    Python keeps as lone surrogates), shown as its bytes; None when all are."""
    for arg in argv:
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            return repr(arg.encode("utf-8", "surrogateescape"))[2:-1]
    return None


def _main(argv: list[str] | None) -> int:
    bad = _undecodable_argument(sys.argv[1:] if argv is None else argv)
    if bad is not None:
        # OpenCV's Python binding crashes the process (SIGSEGV) on such a path in imread,
        # imwrite, VideoCapture or FileStorage: no one-line error, no safe stop, no cleanup.
        # Every path the commands open comes from an argument or from UTF-8 text files
        print(
            f"wmrtrack: error: argument '{bad}' is not valid UTF-8; OpenCV cannot open such "
            "a file name: rename it",
            file=sys.stderr,
        )
        return 2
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
        if exc.errno in _NO_ROOM and not isinstance(exc, OutputError):
            # a full disk, a quota, a file size limit, a read-only file system: the user's to
            # fix, whichever file it hit (a write or flush names none); the command has
            # removed what it had half-written (or kept it and said where) on the way out
            where = "" if exc.filename is None else f"{_short_path(exc.filename)}: "
            print(f"wmrtrack {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return 2
        if exc.filename is None or isinstance(exc, OutputError):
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


def entry() -> None:
    """The console script: ``main``, then the process's exit. A recording whose writer died
    (a full disk) leaves rerun's native threads running, and the interpreter's teardown then
    raced them and aborted now and then (exit 134 after the one-line error, about one run
    in three): once the command has closed what it could, such a process leaves at once."""
    code = main()
    viz = sys.modules.get("wmrtrack.app.viz")
    if viz is not None:
        viz.close_unclosed()
        if viz.abandoned():
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
