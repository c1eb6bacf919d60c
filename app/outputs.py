"""Where commands write, so that no command ever loses data.

An output folder (``--out`` of sim, run and replay) is written as a whole: the run writes
into a temporary sibling folder (same parent, so the final rename stays on one file
system) and that folder is renamed over OUT when the run ends. A reader never sees old and
new files mixed (plots of an earlier run beside a ``--no-plots`` run, a new log.csv beside
an old summary.json), and an interrupted run leaves OUT as it was.

OUT is replaced only when it is missing, empty, or holds an earlier output of this program
and nothing else: every output folder carries a small marker file, ``.wmrtrack-output``,
naming the command, the version and the files written. Any other non-empty folder is
refused (exit 2), and so is an OUT that is, contains or lies inside one of the command's
inputs (a ``--record`` folder, the recording being replayed, a calibration file).

What happens to the temporary folder when a run fails or is interrupted depends on whether
the run can be repeated:

- sim and replay are deterministic functions of their inputs: the temporary folder is
  deleted and OUT keeps the previous output untouched; run the command again.
- a live ``run`` cannot be repeated, and its log.csv, written during the run, is the only
  record of what the robot did. Once the robot is driving (``keep_partial``), a failed run
  still renames its partial outputs over OUT, with ``"complete": false`` and the error in
  the marker, and says so in its error line. A process killed outright (SIGKILL, power) has
  no chance to rename: its outputs stay in the ``.OUT.wmrtrack-tmp-*`` sibling folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from types import TracebackType

from wmrtrack.app.errors import UserError
from wmrtrack.app.version import program_version

MARKER_FILE = ".wmrtrack-output"
PROGRAM = "wmrtrack"
_SHOWN_NAMES = 3  # foreign names listed in a refusal

# an input of the command that an output must keep clear of: (path or None, what it is)
Input = tuple[Path | str | None, str]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _real(path: Path | str) -> Path:
    """The absolute path with symlinks resolved, also for paths that do not exist yet."""
    return Path(os.path.realpath(os.path.abspath(path)))


def _same_file(a: Path, b: Path) -> bool:
    """One file under two names (a hard link)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _inside(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def read_marker(folder: Path) -> dict | None:
    """The marker of an earlier output folder, or None when there is none (or it is not ours)."""
    try:
        marker = json.loads((Path(folder) / MARKER_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(marker, dict) or marker.get("program") != PROGRAM:
        return None
    if not isinstance(marker.get("files"), list):
        return None
    return marker


def _why(exc: OSError, parent: Path) -> str:
    """The reason for a failed mkdir of ``parent``: "File exists" when a part of the path
    is a file, which says nothing to the user; name that file instead."""
    if isinstance(exc, (FileExistsError, NotADirectoryError)):
        for part in (parent, *parent.parents):
            if part.exists() and not part.is_dir():
                return f"{part} is a file, not a folder"
    return str(exc.strerror or exc)


def _refusal(out_shown: Path, folder: Path) -> str | None:
    """Why ``folder`` may not be replaced, or None when it may (missing, empty, ours)."""
    if not folder.exists() and not folder.is_symlink():
        return None
    if not folder.is_dir():
        return f"--out {out_shown} exists and is not a folder"
    try:
        names = set(os.listdir(folder))
    except OSError as exc:
        return f"--out {out_shown}: cannot read the folder: {exc.strerror}"
    if not names:
        return None
    marker = read_marker(folder)
    if marker is None:
        return (
            f"--out {out_shown} is not empty and holds no earlier wmrtrack output; "
            "pick a new or empty folder"
        )
    foreign = sorted(names - set(marker["files"]) - {MARKER_FILE})
    if foreign:
        listed = ", ".join(foreign[:_SHOWN_NAMES]) + (", …" if len(foreign) > _SHOWN_NAMES else "")
        return (
            f"--out {out_shown} holds files wmrtrack did not write there ({listed}); "
            "move them or pick another folder"
        )
    return None


def check_clear_of_inputs(option: str, out: Path | str, inputs: Iterable[Input]) -> None:
    """Refuse an output (file or folder) that is, contains or lies inside an input."""
    real_out = _real(out)
    for path, what in inputs:
        if path is None:
            continue
        real_in = _real(path)
        if real_out == real_in or _same_file(real_out, real_in):
            raise UserError(f"{option} {out} is {what}; it would be overwritten")
        if _inside(real_out, real_in):
            raise UserError(f"{option} {out} lies inside {what} {path}")
        if _inside(real_in, real_out):
            raise UserError(f"{what} {path} lies inside {option} {out}, which is replaced")


class OutputFolder:
    """One run's output folder: write into ``path``; OUT is replaced when the block ends.

    Use as ``with OutputFolder(out, "sim", inputs=...) as folder:``; everything written
    into ``folder.path`` appears in OUT together once the block ends without an exception.
    Set ``keep_partial`` once a failure should still publish what was written (the live run).
    """

    def __init__(self, out: Path | str, command: str, *, inputs: Sequence[Input] = ()) -> None:
        self.shown = Path(out)  # as the user wrote it, for messages
        self.final = _real(out)  # the folder actually replaced (a symlink's target)
        self.command = command
        self.inputs = inputs
        self.keep_partial = False
        self._tmp: Path | None = None
        self._written_in = self.final  # the temporary folder, also after the rename

    @property
    def path(self) -> Path:
        """The temporary folder the run writes into."""
        if self._tmp is None:
            raise RuntimeError("OutputFolder used outside its with-block")
        return self._tmp

    def shown_path(self, path: Path) -> Path:
        """Where ``path`` (inside the temporary folder) will be once OUT is replaced."""
        return self.shown / Path(path).relative_to(self._written_in)

    def __enter__(self) -> OutputFolder:
        check_clear_of_inputs("--out", self.shown, self.inputs)
        if self.final == self.final.parent:
            raise UserError(f"--out {self.shown}: not a folder that can be replaced")
        reason = _refusal(self.shown, self.final)
        if reason is not None:
            raise UserError(reason)
        try:
            self.final.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = self._written_in = Path(
                tempfile.mkdtemp(prefix=f".{self.final.name}.wmrtrack-tmp-", dir=self.final.parent)
            )
            # mkdtemp makes it private (0700); OUT gets the mode mkdir would have given it
            os.chmod(self._tmp, 0o777 & ~_umask())
        except OSError as exc:
            raise UserError(
                f"cannot write the output folder {self.shown}: {_why(exc, self.shown.parent)}"
            ) from None
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self._commit(ended=None)
            return
        if not self.keep_partial:
            self.discard()
            return
        if isinstance(exc, KeyboardInterrupt):
            ended = "interrupted"
        else:
            ended = f"{exc_type.__name__}: {exc}"
        self._commit(ended=ended)
        if isinstance(exc, UserError):
            raise UserError(
                f"{exc}; the partial outputs are in {self.shown}", exc.exit_code
            ) from None
        print(f"wmrtrack {self.command}: the partial outputs are in {self.shown}", file=sys.stderr)

    def discard(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def _commit(self, ended: str | None) -> None:
        tmp = self.path
        files = sorted(os.listdir(tmp))
        marker = {
            "program": PROGRAM,
            "command": self.command,
            "version": program_version(),
            "complete": ended is None,
            "ended": ended,
            "files": files,
        }
        (tmp / MARKER_FILE).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
        # OUT may have changed while the run was going: check again, never replace a stranger
        reason = _refusal(self.shown, self.final)
        if reason is not None:
            raise UserError(f"{reason}; this run's outputs are in {tmp}")
        try:
            os.rename(tmp, self.final)  # atomic when OUT is missing or an empty folder
        except OSError:
            # OUT holds an earlier output: move it aside, move the new one in, then delete
            # the old; a crash in between leaves both folders, never neither
            old = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.wmrtrack-old-", dir=tmp.parent))
            try:
                os.rename(self.final, old / "out")
                os.rename(tmp, self.final)
            except OSError as exc:
                with contextlib.suppress(OSError):
                    if not self.final.exists():
                        os.rename(old / "out", self.final)
                    old.rmdir()  # only once the earlier output is back in place
                raise UserError(
                    f"cannot replace {self.shown}: {exc.strerror}; this run's outputs are in {tmp}"
                ) from None
            shutil.rmtree(old, ignore_errors=True)
        self._tmp = None


def check_output_file(option: str, path: Path | str, inputs: Iterable[Input] = ()) -> None:
    """Refuse, before any work is done, a file output that would overwrite one of the
    command's inputs or cannot be written (a missing folder, a folder in its place, a
    read-only or pseudo file system)."""
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{option} {p} is a folder")
    if p.exists() and not p.is_file():
        raise UserError(f"{option} {p} exists and is not a regular file; it is not replaced")
    check_clear_of_inputs(option, p, inputs)
    parent = _real(p).parent
    if not parent.is_dir():
        raise UserError(f"{option} {p}: no folder {p.parent}")
    # a probe file, since access() says yes to root even on /proc
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", dir=parent)
    except OSError as exc:
        raise UserError(f"{option} {p}: cannot write in {p.parent}: {exc.strerror}") from None
    os.close(fd)
    os.unlink(probe)


@contextlib.contextmanager
def replaced_file(path: Path | str) -> Iterator[Path]:
    """A single-file output written whole: yields a temporary sibling (same suffix, so an
    image encoder picks the same format) that is renamed over ``path`` when the block ends
    without an exception and deleted otherwise. An interrupted or failed write (Ctrl-C in a
    9 s PNG encode, a full disk) leaves the earlier file as it was, never half of a new one.
    A symlink at ``path`` is written through, as open() would. A relative path stays
    relative (OpenCV crashes on an absolute one through a folder whose name is not UTF-8)."""
    given = Path(path)
    final = _real(given) if given.is_symlink() else given
    if final.exists() and not final.is_file():
        # a FIFO, a device (a symlink to /dev/null), a socket: renaming over it would
        # delete it (as root even /dev/null), writing into it could block
        raise UserError(f"{given} exists and is not a regular file; it is not replaced")
    fd, name = tempfile.mkstemp(
        prefix=f".{final.name}.wmrtrack-tmp-", suffix=given.suffix, dir=final.parent
    )
    os.close(fd)
    tmp = final.parent / Path(name).name  # mkstemp's name is absolute: keep the user's form
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private (0600)
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
