"""The per-tick run log: CSV, one row per inner-loop tick, flushed every row so that a run
killed mid-way leaves every tick before the kill readable."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import IO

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


def read_run_log(path: Path) -> dict[str, np.ndarray]:
    """Read a run log back as columns; a torn last line (killed writer) is dropped."""
    text = Path(path).read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the writer died mid-row: drop the torn row
    rows = list(csv.reader(text.splitlines()))
    header, body = rows[0], rows[1:]
    body = [r for r in body if len(r) == len(header)]
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        raw = [r[i] for r in body]
        cols[name] = np.array(raw, dtype=object) if name == "phase" else np.array(raw, dtype=float)
    return cols


class TeeLog:
    """Several run logs written together (the output folder's and a recording's)."""

    def __init__(self, *writers: RunLogWriter) -> None:
        self._writers = writers

    def __call__(self, rec: TickRecord) -> None:
        for w in self._writers:
            w(rec)

    def close(self) -> None:
        for w in self._writers:
            w.close()
