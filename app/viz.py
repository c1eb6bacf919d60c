"""Everything rerun: the one module that imports it, so a rerun upgrade touches one file.

Entity tree (stable, so a saved viewer layout keeps working):
``camera/image`` (+ ``/path``, ``/marker``, ``/R``, ``/P`` overlays), ``floor/path``,
``floor/track``, ``floor/R``, ``floor/P``, ``errors/e1_mm|e2_mm|e3_deg``,
``velocity/v|v_p`` [mm/s], ``turn_rate/omega|omega_p`` [rad/s], ``torque/right|left`` [N·m],
``timing/latency_ms``. Timelines: ``time`` (the run's clock, seconds) and ``frame``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from wmrtrack.app.runlog import robot_track
from wmrtrack.control.path import ReferencePath

APP_ID = "wmrtrack"

# entity → (log column, scale to display unit, colour)
SERIES: dict[str, tuple[str, float, tuple[int, int, int]]] = {
    "errors/e1_mm": ("e1_m", 1e3, (230, 80, 60)),
    "errors/e2_mm": ("e2_m", 1e3, (60, 140, 230)),
    "errors/e3_deg": ("e3_rad", 180.0 / np.pi, (60, 180, 90)),
    "velocity/v": ("v_mps", 1e3, (60, 140, 230)),
    "velocity/v_p": ("v_p_mps", 1e3, (150, 150, 150)),
    "turn_rate/omega": ("omega_radps", 1.0, (60, 140, 230)),
    "turn_rate/omega_p": ("omega_p_radps", 1.0, (150, 150, 150)),
    "torque/right": ("tau_r_nm", 1.0, (230, 80, 60)),
    "torque/left": ("tau_l_nm", 1.0, (60, 140, 230)),
    "timing/latency_ms": ("pose_age_s", 1e3, (200, 120, 40)),
}


def blueprint(with_camera: bool) -> rrb.Blueprint:
    """Viewer layout: camera and floor views on the left, the time series on the right."""
    spatial = [rrb.Spatial2DView(origin="floor", name="floor (top-down, m)")]
    if with_camera:
        spatial.insert(0, rrb.Spatial2DView(origin="camera", name="camera"))
    plots = [
        rrb.TimeSeriesView(origin="errors", name="errors e1, e2 [mm], e3 [deg]"),
        rrb.TimeSeriesView(origin="velocity", name="v, v_p [mm/s]"),
        rrb.TimeSeriesView(origin="turn_rate", name="ω, ω_p [rad/s]"),
        rrb.TimeSeriesView(origin="torque", name="torques [N·m]"),
        rrb.TimeSeriesView(origin="timing", name="pose age [ms]"),
    ]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*spatial), rrb.Vertical(*plots), column_shares=[3, 2]),
        collapse_panels=True,
    )


def open_recording(
    rrd_path: Path | None,
    *,
    spawn: bool = False,
    connect_url: str | None = None,
    with_camera: bool = False,
    recording_id: str | None = None,
) -> rr.RecordingStream:
    """A recording stream writing to ``rrd_path`` and/or a live viewer."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    bp = blueprint(with_camera)
    sinks: list = []
    if spawn and _spawn_viewer(rec):
        sinks.append(rr.GrpcSink())
    elif connect_url:
        sinks.append(rr.GrpcSink(connect_url))
    if rrd_path is not None:
        sinks.append(rr.FileSink(str(rrd_path)))
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=bp)
    for entity, (_, _, colour) in SERIES.items():
        rec.log(entity, rr.SeriesLines(colors=[colour], names=entity.split("/")[-1]), static=True)
    return rec


def _spawn_viewer(rec: rr.RecordingStream) -> bool:
    """Start a rerun viewer; on failure say why on one line and go on without it (the run
    and its recording.rrd matter more than the live view)."""
    # rerun-sdk installs the viewer next to this interpreter; a venv used by absolute path
    # without being activated does not have that folder on PATH
    bin_dir = str(Path(sys.executable).parent)
    if bin_dir not in os.environ.get("PATH", "").split(os.pathsep):
        os.environ["PATH"] = bin_dir + os.pathsep + os.environ.get("PATH", "")
    try:
        rec.spawn(connect=False)  # start a viewer; the gRPC sink connects to it
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(
            f"wmrtrack: no live viewer ({first}); recording.rrd is still written", file=sys.stderr
        )
        return False
    return True


def log_path(rec: rr.RecordingStream, path_xy_m: np.ndarray, entity: str = "floor/path") -> None:
    rec.log(entity, rr.LineStrips2D([np.asarray(path_xy_m)], colors=[(40, 40, 40)]), static=True)


def log_run_columns(
    rec: rr.RecordingStream, cols: dict[str, np.ndarray], path: ReferencePath
) -> None:
    """Send a whole run's log in one batch per entity (fast: no per-tick calls)."""
    t = cols["t_s"]
    times = [rr.TimeColumn("time", duration=t)]
    log_path(rec, path.points_m)
    for entity, (col, scale, _) in SERIES.items():
        y = cols[col] * scale
        rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=y))
    x, y, _, _, _, _ = robot_track(cols, 0.0)  # the axle centre's track
    step = max(1, len(t) // 400)  # the track as a growing strip would be quadratic; sample it
    track = np.column_stack([x, y])
    rec.log(
        "floor/track",
        rr.LineStrips2D([track[np.isfinite(track[:, 0])]], colors=[(60, 140, 230)]),
        static=True,
    )
    for i in range(0, len(t), step):
        rec.set_time("time", duration=float(t[i]))
        rec.log(
            "floor/R",
            rr.Points2D([[cols["xr_m"][i], cols["yr_m"][i]]], radii=0.006, colors=[(230, 80, 60)]),
        )
        rec.log(
            "floor/P",
            rr.Points2D([[cols["xp_m"][i], cols["yp_m"][i]]], radii=0.006, colors=[(60, 180, 90)]),
        )


def log_camera_frame(
    rec: rr.RecordingStream,
    t_s: float,
    index: int,
    image_bgr: np.ndarray,
    *,
    scale: float = 0.5,
    jpeg_quality: int = 80,
    marker_px: np.ndarray | None = None,
    r_px: np.ndarray | None = None,
    p_px: np.ndarray | None = None,
) -> None:
    """The camera image (downscaled, JPEG) with the marker, R and P drawn over it."""
    import cv2

    rec.set_time("time", duration=t_s)
    rec.set_time("frame", sequence=index)
    small = image_bgr
    if scale != 1.0:
        small = cv2.resize(image_bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    rgb = cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
    rec.log("camera/image", rr.Image(rgb).compress(jpeg_quality=jpeg_quality))
    if marker_px is not None:
        quad = np.vstack([marker_px, marker_px[:1]]) * scale
        rec.log("camera/image/marker", rr.LineStrips2D([quad], colors=[(255, 200, 0)]))
    else:
        rec.log("camera/image/marker", rr.Clear(recursive=False))
    for name, pt, colour in (("R", r_px, (230, 80, 60)), ("P", p_px, (60, 180, 90))):
        if pt is not None and np.all(np.isfinite(pt)):
            rec.log(
                f"camera/image/{name}",
                rr.Points2D([np.asarray(pt) * scale], radii=4, colors=[colour]),
            )


def log_image_path(rec: rr.RecordingStream, path_px: np.ndarray, scale: float = 0.5) -> None:
    """The detected path drawn on the camera image (static: detected once)."""
    pts = np.asarray(path_px, dtype=float)
    pts = pts[np.all(np.isfinite(pts), axis=1)] * scale
    rec.log("camera/image/path", rr.LineStrips2D([pts], colors=[(0, 200, 255)]), static=True)


def close(rec: rr.RecordingStream) -> None:
    """Flush everything to the sinks. A live viewer that went away (or never came up: no
    display) must not cost the run its ending; the file sink is flushed regardless."""
    try:
        rec.flush(timeout_sec=2.0)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"wmrtrack: live viewer unreachable ({first})", file=sys.stderr)
    rec.disconnect()
