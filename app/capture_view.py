"""`calibrate capture`'s viewer: each saved view with its corners, and the 4×4 coverage grid
after it (green: corners seen there, red: none yet), on the ``view`` timeline.

Written to ``--rrd FILE`` and/or streamed to a spawned viewer (``--viewer``), as `run` does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from wmrtrack.app.viz import APP_ID, _spawn_viewer
from wmrtrack.calibration.intrinsics import GridCoverage

CELL_PX = 64  # one grid cell in the coverage image
COVERED_RGB = (40, 170, 70)
EMPTY_RGB = (200, 50, 50)
IMAGE_SCALE = 0.5  # views are logged at half size: a 15-view capture stays a few MB


def coverage_image(grid: GridCoverage) -> np.ndarray:
    """The grid as an RGB image, one CELL_PX square per cell, 1 px dark lines between."""
    n = grid.covered.shape[0]
    img = np.empty((n * CELL_PX, n * CELL_PX, 3), np.uint8)
    for r in range(n):
        for c in range(n):
            rgb = COVERED_RGB if grid.covered[r, c] else EMPTY_RGB
            img[r * CELL_PX : (r + 1) * CELL_PX, c * CELL_PX : (c + 1) * CELL_PX] = rgb
    img[::CELL_PX] = 30
    img[:, ::CELL_PX] = 30
    return img


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="camera", name="view saved (corners found)"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="coverage", name="coverage, 4x4 (green: seen)"),
                rrb.TextDocumentView(origin="advice", name="what to add"),
                row_shares=[3, 1],
            ),
            column_shares=[2, 1],
        ),
        rrb.TimePanel(timeline="view", state="collapsed"),
        collapse_panels=True,
    )


class CaptureView:
    """One capture's recording; ``log`` after each saved view."""

    def __init__(self, rrd_path: Path | None, spawn: bool = False) -> None:
        self.rec = rr.RecordingStream(APP_ID + "-capture")
        self.rec.set_log_time_enabled(False)
        sinks: list = []
        if spawn and _spawn_viewer(self.rec):
            sinks.append(rr.GrpcSink())
        if rrd_path is not None:
            sinks.append(rr.FileSink(str(rrd_path)))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())

    def log(self, view: int, image: np.ndarray, corners_px: np.ndarray, grid: GridCoverage) -> None:
        import cv2

        self.rec.set_time("view", sequence=view)
        small = cv2.resize(
            image, None, fx=IMAGE_SCALE, fy=IMAGE_SCALE, interpolation=cv2.INTER_AREA
        )
        if small.ndim == 3:
            small = cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
        self.rec.log("camera/image", rr.Image(small))
        self.rec.log(
            "camera/corners",
            rr.Points2D(corners_px * IMAGE_SCALE, radii=2.0, colors=[COVERED_RGB]),
        )
        self.rec.log("coverage/grid", rr.Image(coverage_image(grid)))
        advice = grid.describe() or "every cell holds corners: the coverage is complete"
        self.rec.log("advice", rr.TextDocument(advice))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
