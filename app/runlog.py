"""The per-tick run log: CSV, one row per inner-loop tick, flushed every row so that a run
killed mid-way leaves every tick before the kill readable."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import IO, Protocol

import numpy as np

from wmrtrack.app.loop import TickRecord

FIELDS = [f.name for f in dataclasses.fields(TickRecord)]


def _fmt(v: object) -> object:
    # repr-exact floats keep replays byte-identical and round-trip losslessly
    if isinstance(v, float | np.floating):
        v = float(v)
        return repr(v) if math.isfinite(v) else "nan"
    return v


class RunLogWriter:
    """Append TickRecords to ``path`` as CSV with a header, flushing each row."""

    def __init__(self, path: Path) -> None:
        self._fh: IO[str] = open(path, "w", newline="", encoding="utf-8")
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(FIELDS)
        self._fh.flush()

    def __call__(self, rec: TickRecord) -> None:
        self._w.writerow([_fmt(getattr(rec, f)) for f in FIELDS])
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def records_to_columns(records: list[TickRecord]) -> dict[str, np.ndarray]:
    """Column arrays (floats; the phase column as strings) from a list of records."""
    out: dict[str, np.ndarray] = {}
    for name in FIELDS:
        values = [getattr(r, name) for r in records]
        out[name] = np.array(values, dtype=object if name == "phase" else float)
    return out


def robot_track(
    cols: dict[str, np.ndarray], d_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """The robot's track to score and draw: (x, y, heading of P_o, x_p, y_p, from truth).

    The true pose where the log has it (simulation), else the measured one; P from eq. 15.
    """
    truth = bool(np.any(np.isfinite(cols["true_x_m"])))
    if not truth:
        return (cols["x_m"], cols["y_m"], cols["heading_rad"], cols["xp_m"], cols["yp_m"], False)
    x, y, h = cols["true_x_m"], cols["true_y_m"], cols["true_heading_rad"]
    return x, y, h, x + d_m * np.cos(h), y + d_m * np.sin(h), True


class RunLogError(ValueError):
    """A run log that cannot be read back; the message names the file, line and column."""


# columns a log must have to be replayed or scored; others missing read as NaN (a log of
# an older version, or one with columns added since)
REQUIRED_COLUMNS = ("t_s",)


def read_run_log(path: Path) -> dict[str, np.ndarray]:
    """Read a run log back as columns; a torn last line (killed writer) is dropped.

    Raises
    ------
    RunLogError
        Not a regular file, not UTF-8, empty, no ``t_s`` column, a damaged row (before the
        last), a value that is not a number, or tick times that are not finite.
    """
    path = Path(path)
    if not path.is_file():
        raise RunLogError(f"{path}: {'not a regular file' if path.exists() else 'no such file'}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise RunLogError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise RunLogError(f"{path}: cannot read: {exc.strerror}") from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the writer died mid-row: drop the torn row
    try:
        rows = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise RunLogError(f"{path}: not CSV ({exc})") from None
    if not rows:
        raise RunLogError(f"{path}: empty (no header)")
    header, body = rows[0], rows[1:]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing or len(set(header)) != len(header):
        raise RunLogError(
            f"{path}: not a run log (header lacks {', '.join(missing)})"
            if missing
            else f"{path}: not a run log (repeated column names in the header)"
        )
    for n, r in enumerate(body, start=2):
        if len(r) != len(header) and n < len(rows):
            # a short or long row with rows after it is damage, not a killed writer
            raise RunLogError(f"{path}: line {n}: {len(r)} fields instead of {len(header)}")
    body = [r for r in body if len(r) == len(header)]
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        raw = [r[i] for r in body]
        if name == "phase":
            cols[name] = np.array(raw, dtype=object)
            continue
        try:
            cols[name] = np.array(raw, dtype=float)
        except ValueError:
            n, bad = next((n, v) for n, v in enumerate(raw, start=2) if not _is_float(v))
            raise RunLogError(f"{path}: line {n}: {name}: not a number: {bad[:40]!r}") from None
    if not np.all(np.isfinite(cols["t_s"])):
        n = int(np.argmin(np.isfinite(cols["t_s"]))) + 2
        raise RunLogError(f"{path}: line {n}: t_s: not a finite time")
    back = np.nonzero(np.diff(cols["t_s"]) < 0)[0]
    if len(back):
        n = int(back[0]) + 3
        raise RunLogError(f"{path}: line {n}: t_s goes back: the rows are out of order")
    # NaN is the log's "not measured" (a tick without a wheel-speed sample); an infinite
    # value is nothing the loop writes (it refuses such telemetry, limits its torques)
    for name, values in cols.items():
        if name != "phase" and np.isinf(values).any():
            n = int(np.argmax(np.isinf(values))) + 2
            raise RunLogError(f"{path}: line {n}: {name}: infinite")
    for name in FIELDS:  # absent columns read as "not measured"
        if name not in cols:
            cols[name] = np.full(
                len(body),
                "" if name == "phase" else np.nan,
                dtype=object if name == "phase" else float,
            )
    return cols


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


class TickSink(Protocol):
    """What the loop's ticks can go to: a run log, or the viewer's viz.SeriesStream."""

    def __call__(self, rec: TickRecord) -> None: ...

    def close(self) -> None: ...


class TeeLog:
    """Several tick sinks fed together (the output folder's log, a recording's, the
    viewer's stream)."""

    def __init__(self, *writers: TickSink) -> None:
        self._writers = writers

    def __call__(self, rec: TickRecord) -> None:
        for w in self._writers:
            w(rec)

    def close(self) -> None:
        for w in self._writers:
            w.close()
