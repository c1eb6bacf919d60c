"""What vision saw, written into every mode's output folder (sim, run, replay).

``vision.csv``: one row per processed frame — capture time, whether the marker was found
and used, the robot pose, the detection's quality and flags, and, where the frame source
knows the truth (the renderer), the true pose and the errors against it; the pose's 1-σ
position and heading uncertainty (vision/pose_uncertainty.py). ``path.csv``: the detected
centreline, ``x_m,y_m`` in order from the start.

Rows are flushed as they come, so a run that is killed leaves every frame it processed.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmrtrack.app.perception import FrameResult, pose_error
from wmrtrack.drivers.interfaces import Frame

VISION_CSV = "vision.csv"
PATH_CSV = "path.csv"

HEADER = (
    "index",
    "t_capture_s",
    "marker_found",
    "used",
    "x_m",
    "y_m",
    "heading_rad",
    "residual_mm",
    "size_px",
    "flags",
    "marker_visible",  # truth: all four corners in the image (empty when unknown)
    "true_x_m",
    "true_y_m",
    "true_heading_rad",
    "pos_err_mm",
    "heading_err_deg",
    "position_sigma_mm",  # 1-σ: √trace of the 2x2 position covariance (calibration + corners)
    "heading_sigma_deg",
)
_FLUSH_EVERY = 30  # rows: once a second at 30 fps


@dataclass
class VisionLog:
    """Collects the per-frame rows (for the summary) and streams them to ``path``."""

    path: Path | None = None
    rows: list[tuple] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._fh = None
        self._writer = None
        if self.path is not None:
            self._fh = open(self.path, "w", newline="", encoding="utf-8")
            self._writer = csv.writer(self._fh, lineterminator="\n")
            self._writer.writerow(HEADER)
            self._fh.flush()

    def add(self, frame: Frame, result: FrameResult) -> None:
        det, truth = result.detection, frame.truth
        nan = math.nan
        x = y = h = res = size = nan
        if det is not None:
            x, y, h = det.pose.x_m, det.pose.y_m, det.pose.heading_rad
            res, size = det.quality.residual_m * 1e3, det.quality.size_px
        visible: bool | str = ""
        tx = ty = th = pos = head = nan
        if truth is not None:
            visible = bool(truth.marker_visible)
            if truth.pose is not None:
                tx, ty, th = truth.pose.x_m, truth.pose.y_m, truth.pose.heading_rad
                if det is not None:
                    e_pos, e_head = pose_error(det, tx, ty, th)
                    pos, head = e_pos * 1e3, math.degrees(e_head)
        row = (
            frame.index,
            frame.t_s,
            det is not None,
            result.measurement is not None,
            x,
            y,
            h,
            res,
            size,
            "|".join(sorted(det.flags)) if det is not None else "",
            visible,
            tx,
            ty,
            th,
            pos,
            head,
            result.uncertainty.position_sigma_mm if result.uncertainty is not None else nan,
            result.uncertainty.heading_sigma_deg if result.uncertainty is not None else nan,
        )
        self.rows.append(row)
        if self._writer is not None:
            self._writer.writerow(row)
            if len(self.rows) % _FLUSH_EVERY == 0:
                self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def summary(self) -> dict:
        """Counts, and the errors against the truth where it is known."""
        n = len(self.rows)
        visible = [r for r in self.rows if r[10] is True]
        pos = np.array([r[14] for r in self.rows if math.isfinite(r[14])])
        head = np.abs(np.array([r[15] for r in self.rows if math.isfinite(r[15])]))

        def stats(a: np.ndarray) -> dict:
            if not len(a):
                return {"mean": None, "median": None, "max": None}
            return {
                "mean": round(float(a.mean()), 4),
                "median": round(float(np.median(a)), 4),
                "max": round(float(a.max()), 4),
            }

        return {
            "frames": n,
            "frames_marker_visible": len(visible),
            "frames_no_marker": sum(1 for r in self.rows if not r[2]),
            "frames_visible_but_missed": sum(1 for r in visible if not r[2]),
            "frames_rejected": sum(1 for r in self.rows if r[2] and not r[3]),
            "marker_position_error_mm": stats(pos),
            "marker_heading_error_deg": stats(head),
        }


def write_path_csv(path: Path, points_m: np.ndarray) -> None:
    """The detected centreline, ``x_m,y_m``, from the start."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(("x_m", "y_m"))
        w.writerows((f"{x:.6f}", f"{y:.6f}") for x, y in np.asarray(points_m))


def read_vision_csv(path: Path) -> dict[str, np.ndarray]:
    """vision.csv back as columns (numbers as float, flags as str, booleans as bool)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, np.ndarray] = {}
    for name in HEADER:
        vals = [r[name] for r in rows]
        if name == "flags":
            out[name] = np.array(vals, dtype=object)
        elif name in ("marker_found", "used", "marker_visible"):
            out[name] = np.array([v == "True" for v in vals])
        else:
            out[name] = np.array([float(v) if v != "" else math.nan for v in vals])
    return out
