"""Everything rerun: the one module that imports it, so a rerun upgrade touches one file.

Entity tree (stable, so a saved viewer layout keeps working; later viewer content goes into
this tree and the layout of ``blueprint``)::

    camera/image                 the camera frame (every n-th), JPEG         frame, time
    camera/image/path            the path detected in the survey image       static
    camera/image/path/others     tape pieces vision saw and left out of the path  static
    camera/image/marker          the marker's outline                        frame, time
    camera/image/R, /P           reference and tracking point                frame, time
    floor                        view coordinates: x right, y up [m]         static
    floor/grid                   0.1 m grid over the run's area              static
    floor/path                   the path the run is scored against          static
    floor/path/others            the same pieces on the floor                static
    floor/detected_path          the path vision found in the survey image   static
    floor/track                  the axle centre's track (at the end)        static
    floor/robot                  body outline at the measured pose           frame, time
    floor/robot/heading          arrow from the axle centre P_o to P         frame, time
    floor/R, floor/P             reference point R, tracking point P         frame, time
    errors/e1, errors/e2         [mm]  (eq. 19)                              time, frame
    heading_error/e3             [deg]                                       time, frame
    velocity/v, velocity/v_p     [mm/s] measured (wide) and command (thin)   time, frame
    velocity_error/v_minus_v_p   [mm/s]                                      time, frame
    turn_rate/omega, /omega_p    [rad/s] measured (wide) and command (thin)  time, frame
    turn_rate_error/omega_minus_omega_p  [rad/s]                             time, frame
    torque/right, torque/left    [N·m]                                       time, frame
    timing/pose_age              [ms] per tick                               time, frame
    timing/exposure_to_grab, /grab_to_pose, /pose_to_command, /total
                                 [ms] the latency chain, per frame (at the end)   time

Timelines: ``time`` (the run's clock [s], the default in the viewer) and ``frame`` (the
camera frame's index; a control tick carries the index of the newest frame exposed before
it). No ``log_time``: a sim's wall time says nothing about the run.

Units are SI everywhere else; the display units above are applied here, at the edge.
Colours come from app/palette.py, shared with the matplotlib figures.

Two ways in: ``SeriesStream`` is fed every tick by the loop's sink and sends the series in
chunks of ``STREAM_CHUNK_S`` of run time, so a live viewer watches them grow;
``log_run_columns`` sends a whole run's log at once (replay, which writes its recording
after the run). Both send the same values through ``_send_series``.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from wmrtrack.app import palette
from wmrtrack.app.errors import UserError
from wmrtrack.app.loop import TickRecord
from wmrtrack.app.runlog import robot_track
from wmrtrack.control.path import ReferencePath
from wmrtrack.control.types import Pose

APP_ID = "wmrtrack"
RAD2DEG = 180.0 / math.pi

STREAM_CHUNK_S = 0.2  # [s] of run time per chunk of streamed series: a live plot grows at 5 Hz
# [s] the same with no live viewer, only recording.rrd: every chunk costs the web viewer
# time to load (0.2 s chunks made the paper run ~1500 chunks and slowed its loading several
# times over); 2 s still lets the plots grow while a file loads
FILE_CHUNK_S = 2.0
# [s] wall time the SDK gathers logged rows (images, overlays) into one chunk with no live
# viewer: its default 0.2 s makes a chunk per image or two on a loaded machine
FILE_BATCH_S = 1.0
# a file-only recording's close: this many 2 s flushes, as long as the file still grows
# (a slow disk), before a writer that stopped is given up (viz.close)
FILE_FLUSH_TRIES = 30
_ABANDONED: list[rr.RecordingStream] = []  # streams whose writer died (see _abandon)
# streams opened and not closed yet, each with its file when it writes to a file and
# nothing else (see close); held so that none is dropped by the garbage collector (a
# stream's __del__ disconnects it, which waits for ever on a dead writer: a command that
# failed on a full disk went from its one-line error to a hang or an abort); the ones left
# at exit are closed by close_unclosed, before rerun's own exit handler
_UNCLOSED: dict[rr.RecordingStream, Path | None] = {}
FLOOR_MARGIN_M = 0.05  # [m] around the run's area in the floor view, so no end is clipped
GRID_STEP_M = 0.1  # [m] floor grid spacing
# [N·m] the torque plot's default range: steady tracking needs ±0.15 N·m, the start's
# spike (up to the 2 N·m limit) would set the auto range and flatten the rest; zoom out
# (double-click) to see the spike
TORQUE_VIEW_NM = 0.4
TIMING_WINDOW_S = 1.0  # [s] the timing plot's window before the time cursor
BODY_LENGTH_M = 0.24  # [m] drawn body outline (the synthetic robot's box); width is 2·b
FLOOR_R_RADIUS_M = 0.009  # R larger than P and P drawn on top: ~1 mm apart, both seen
FLOOR_P_RADIUS_M = 0.0045
IMAGE_R_RADIUS_PX = 6.0
IMAGE_P_RADIUS_PX = 3.0
FLOOR_SAMPLE_S = 1.0 / 30.0  # [s] floor R/P/robot from the ticks when there is no camera


@dataclass(frozen=True)
class Series:
    """One plotted series: a log column (or a difference of two) in a display unit."""

    entity: str
    columns: tuple[str, ...]  # one column, or (a, b) for a − b
    scale: float  # SI → display unit
    colour: palette.RGB
    name: str  # legend name; the view's title carries the unit
    width: float = 1.5  # [UI points]
    step: bool = False  # a step plot (held values, e.g. ages), never averaged

    def values(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        y = np.asarray(cols[self.columns[0]], dtype=float)
        if len(self.columns) == 2:
            y = y - np.asarray(cols[self.columns[1]], dtype=float)
        return y * self.scale


MM = 1e3
SERIES: tuple[Series, ...] = (
    Series("errors/e1", ("e1_m",), MM, palette.E1, "e1"),
    Series("errors/e2", ("e2_m",), MM, palette.E2, "e2"),
    Series("heading_error/e3", ("e3_rad",), RAD2DEG, palette.E3, "e3"),
    # measured wide and light under the command thin and dark: where they agree the
    # command is a dark line inside the band, where they part both are seen
    Series("velocity/v", ("v_mps",), MM, palette.MEASURED, "v (measured)", width=5.0),
    Series("velocity/v_p", ("v_p_mps",), MM, palette.COMMAND, "v_p (command)", width=1.0),
    Series("velocity_error/v_minus_v_p", ("v_mps", "v_p_mps"), MM, palette.MEASURED, "v − v_p"),
    Series("turn_rate/omega", ("omega_radps",), 1.0, palette.MEASURED, "ω (measured)", 5.0),
    Series("turn_rate/omega_p", ("omega_p_radps",), 1.0, palette.COMMAND, "ω_p (command)", 1.0),
    Series(
        "turn_rate_error/omega_minus_omega_p",
        ("omega_radps", "omega_p_radps"),
        1.0,
        palette.MEASURED,
        "ω − ω_p",
    ),
    Series("torque/right", ("tau_r_nm",), 1.0, palette.RIGHT, "right wheel"),
    Series("torque/left", ("tau_l_nm",), 1.0, palette.LEFT, "left wheel"),
    Series("timing/pose_age", ("pose_age_s",), MM, palette.POSE_AGE, "pose age", step=True),
)
# the latency chain of a frame (summary.latency_summary's stages): key → (entity, colour)
LATENCY_SERIES: dict[str, tuple[str, palette.RGB]] = {
    "exposure_to_grab": ("timing/exposure_to_grab", palette.EXPOSURE_TO_GRAB),
    "grab_to_pose": ("timing/grab_to_pose", palette.GRAB_TO_POSE),
    "pose_to_command": ("timing/pose_to_command", palette.POSE_TO_COMMAND),
    "total": ("timing/total", palette.LATENCY_TOTAL),
}
# vision's 1-σ of each frame's pose (PoseUncertainty), in the plots of the errors it bounds:
# entity → name; one value per frame, buffered by SeriesStream.add_floor
POSE_SIGMA_SERIES: dict[str, str] = {
    "errors/position_sigma": "vision 1-σ position (√trace)",
    "heading_error/heading_sigma": "vision 1-σ heading",
}
# the columns of a tick the stream keeps (the series' and the floor's)
_TICK_COLUMNS = tuple(
    sorted(
        {c for s in SERIES for c in s.columns}
        | {"x_m", "y_m", "heading_rad", "xp_m", "yp_m", "xr_m", "yr_m"}
    )
)


def _plot(origin: str, title: str, corner: rrb.components.Corner2D, **kw) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin=origin,
        name=title,
        plot_legend=rrb.PlotLegend(corner=corner, visible=True),
        **kw,
    )


def blueprint(
    with_camera: bool,
    floor_xy_m: np.ndarray | None = None,
    pose_age_max_s: float | None = None,
) -> rrb.Blueprint:
    """Viewer layout: camera and floor views on the left, a grid of plots on the right.

    ``floor_xy_m`` (N×2, the path) sets the floor view's default bounds: its box, widened
    by the robot's half size (drawn around the path) and ``FLOOR_MARGIN_M``.
    ``pose_age_max_s`` (the camera's latency plus a frame period: the largest pose age
    expected) makes the timing plot twice as high, so its legend sits above the data.
    Other legends sit in the corner the paper scenario's curves leave free.
    """
    c = rrb.components.Corner2D
    floor_kw = {}
    if floor_xy_m is not None and len(floor_xy_m):
        lo, hi = _floor_box(floor_xy_m)
        floor_kw["visual_bounds"] = rrb.VisualBounds2D(
            x_range=(lo[0], hi[0]), y_range=(lo[1], hi[1])
        )
    floor = rrb.Spatial2DView(
        origin="floor",
        name="floor, top-down: x right, y up [m]",
        rulers=rrb.Rulers(True, name_x="x [m]", name_y="y [m]"),
        **floor_kw,
    )
    spatial: list = [floor]
    if with_camera:
        spatial.insert(0, rrb.Spatial2DView(origin="camera", name="camera"))
    plots = rrb.Grid(
        _plot("errors", "e1, e2 [mm]", c.RightTop),
        _plot("heading_error", "e3 [deg]", c.RightBottom),
        _plot("velocity", "v, v_p [mm/s]", c.RightBottom),
        _plot("velocity_error", "v − v_p [mm/s]", c.RightBottom),
        _plot("turn_rate", "ω, ω_p [rad/s]", c.RightBottom),
        _plot("turn_rate_error", "ω − ω_p [rad/s]", c.RightBottom),
        _plot(
            "torque",
            "τ right, left [N·m]",
            c.RightTop,
            axis_y=rrb.ScalarAxis(range=(-TORQUE_VIEW_NM, TORQUE_VIEW_NM)),
        ),
        # a 30 Hz sawtooth over a whole run is a band at any width: show the last
        # TIMING_WINDOW_S before the cursor, where each tooth and each peak is seen
        _plot(
            "timing",
            f"pose age, latency chain [ms], last {TIMING_WINDOW_S:g} s",
            c.RightTop,
            axis_y=None
            if pose_age_max_s is None
            else rrb.ScalarAxis(range=(0.0, 2.0 * pose_age_max_s * MM)),
            time_ranges=rrb.VisibleTimeRange(
                "time",
                start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TIMING_WINDOW_S),
                end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
            ),
        ),
        grid_columns=2,
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*spatial), plots, column_shares=[1, 1]),
        rrb.TimePanel(timeline="time", state="collapsed"),
        collapse_panels=True,
    )


def _floor_box(xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The floor view's area: the points' box, widened by the robot's half length (the
    robot drawn on the path's ends and sides stays inside) and ``FLOOR_MARGIN_M``."""
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    pad = BODY_LENGTH_M / 2.0 + FLOOR_MARGIN_M
    return xy.min(axis=0) - pad, xy.max(axis=0) + pad


def open_recording(
    rrd_path: Path | None,
    *,
    spawn: bool = False,
    connect_url: str | None = None,
    with_camera: bool = False,
    recording_id: str | None = None,
    floor_xy_m: np.ndarray | None = None,
    pose_age_max_s: float | None = None,
) -> rr.RecordingStream:
    """A recording stream writing to ``rrd_path`` and/or a live viewer.

    ``floor_xy_m`` (the path, when known before the run) fits the floor view and its grid;
    ``pose_age_max_s`` scales the timing plot (see ``blueprint``).
    """
    live = spawn or bool(connect_url)
    batcher = None if live else rr.ChunkBatcherConfig(flush_tick=FILE_BATCH_S)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=batcher)
    rec.set_log_time_enabled(False)  # the run's own clock is `time`; wall time misleads in sim
    bp = blueprint(with_camera, floor_xy_m, pose_age_max_s)
    sinks: list = []
    if spawn and _spawn_viewer(rec):
        sinks.append(rr.GrpcSink())
    elif connect_url:
        sinks.append(rr.GrpcSink(connect_url))
    file_only = rrd_path is not None and not sinks
    if rrd_path is not None:
        sinks.append(rr.FileSink(str(rrd_path)))
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=bp)
    _UNCLOSED[rec] = Path(rrd_path) if file_only else None
    _log_styles(rec)
    if floor_xy_m is not None and len(floor_xy_m):
        _log_grid(rec, floor_xy_m)
    return rec


def _log_styles(rec: rr.RecordingStream) -> None:
    """Everything that never changes, once and statically: the floor's axes, the series'
    names, colours and line styles, the points' sizes and colours."""
    rec.log("floor", rr.ViewCoordinates.for_2d(x="right", y="up"), static=True)
    for s in SERIES:
        rec.log(s.entity, _series_style(s.name, s.colour, s.width, s.step), static=True)
    for key, (entity, colour) in LATENCY_SERIES.items():
        rec.log(entity, _series_style(key.replace("_", " "), colour, 1.5, True), static=True)
    for entity, name in POSE_SIGMA_SERIES.items():
        rec.log(entity, _series_style(name, palette.POSE_SIGMA, 1.0, True), static=True)
    for name, radius, colour, order in (
        ("R", FLOOR_R_RADIUS_M, palette.REFERENCE_R, 20.0),
        ("P", FLOOR_P_RADIUS_M, palette.TRACKING_P, 21.0),
    ):
        rec.log(
            f"floor/{name}",
            rr.Points2D.from_fields(radii=[radius], colors=[colour], draw_order=order),
            static=True,
        )
    rec.log(
        "floor/robot",
        rr.LineStrips2D.from_fields(radii=[0.002], colors=[palette.ROBOT], draw_order=15.0),
        static=True,
    )
    rec.log(
        "floor/robot/heading",
        rr.Arrows2D.from_fields(radii=[0.004], colors=[palette.ROBOT], draw_order=16.0),
        static=True,
    )


def _series_style(name: str, colour: palette.RGB, width: float, step: bool) -> rr.SeriesLines:
    alpha = 110 if width > 2.0 else 255  # a wide measured band lets the command show through
    return rr.SeriesLines(
        colors=[(*colour, alpha)],
        widths=[width],
        names=[name],
        # an age or a latency is held until the next sample: steps, and when zoomed out the
        # extremes, never an average that hides the peaks
        interpolation_mode="StepAfter" if step else None,
        aggregation_policy="MinMax" if step else None,
    )


def _log_grid(rec: rr.RecordingStream, xy_m: np.ndarray) -> None:
    """A light 0.1 m grid over the run's area plus margin (a scale to read metres by)."""
    lo, hi = _floor_box(xy_m)
    lo, hi = np.floor(lo / GRID_STEP_M) * GRID_STEP_M, np.ceil(hi / GRID_STEP_M) * GRID_STEP_M
    xs = np.arange(lo[0], hi[0] + GRID_STEP_M / 2, GRID_STEP_M)
    ys = np.arange(lo[1], hi[1] + GRID_STEP_M / 2, GRID_STEP_M)
    strips = [[(x, lo[1]), (x, hi[1])] for x in xs] + [[(lo[0], y), (hi[0], y)] for y in ys]
    rec.log(
        "floor/grid",
        rr.LineStrips2D(strips, radii=0.0008, colors=[palette.GRID], draw_order=-10.0),
        static=True,
    )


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


def log_path(
    rec: rr.RecordingStream,
    path_xy_m: np.ndarray,
    entity: str = "floor/path",
    colour: palette.RGB = palette.PATH_REFERENCE,
) -> None:
    """A path on the floor (static). ``floor/path`` is drawn wider than the detected path
    on top of it, so both are seen where they agree."""
    radius = 0.004 if entity == "floor/path" else 0.0015
    rec.log(
        entity,
        rr.LineStrips2D([np.asarray(path_xy_m)], radii=radius, colors=[colour], draw_order=0.0),
        static=True,
    )


def _time_columns(t_s: np.ndarray, frame: np.ndarray | None) -> list:
    times = [rr.TimeColumn("time", duration=np.asarray(t_s, dtype=float))]
    if frame is not None:
        times.append(rr.TimeColumn("frame", sequence=np.asarray(frame, dtype=np.int64)))
    return times


def _send_series(
    rec: rr.RecordingStream, cols: dict[str, np.ndarray], frame: np.ndarray | None = None
) -> None:
    """Send the plotted series of ``cols`` (a run's log, or a chunk of one) as columns."""
    times = _time_columns(cols["t_s"], frame)
    for s in SERIES:
        rec.send_columns(
            s.entity, indexes=times, columns=rr.Scalars.columns(scalars=s.values(cols))
        )


def _send_floor(
    rec: rr.RecordingStream,
    t_s: np.ndarray,
    frame: np.ndarray | None,
    r_xy: np.ndarray,
    poses: np.ndarray,
    d_m: float,
    half_axle_m: float,
) -> None:
    """R, P and the robot (outline and heading arrow) at each row, as columns.

    ``poses`` (N×3: x, y, heading) may hold NaN where no pose was measured: that row draws
    no P and no robot (an empty row, so the last one is not left standing).
    """
    times = _time_columns(t_s, frame)
    rec.send_columns("floor/R", indexes=times, columns=rr.Points2D.columns(positions=r_xy))
    keep = np.all(np.isfinite(poses), axis=1)
    n = keep.astype(int)  # instances per row: one, or none without a pose
    p = poses[keep]
    h = p[:, 2]
    heading = np.column_stack([np.cos(h), np.sin(h)])
    p_xy = p[:, :2] + d_m * heading  # eq. 15
    rec.send_columns(
        "floor/P", indexes=times, columns=rr.Points2D.columns(positions=p_xy).partition(n)
    )
    outlines = [_outline(Pose(*row), half_axle_m) for row in p]
    rec.send_columns(
        "floor/robot",
        indexes=times,
        columns=rr.LineStrips2D.columns(strips=outlines).partition(n),
    )
    rec.send_columns(
        "floor/robot/heading",
        indexes=times,
        columns=rr.Arrows2D.columns(origins=p[:, :2], vectors=d_m * heading).partition(n),
    )


def _outline(pose: Pose, half_axle_m: float) -> np.ndarray:
    """The body's rectangle (``BODY_LENGTH_M`` × 2·b, centred on P_o), closed, in F."""
    a, b = BODY_LENGTH_M / 2.0, half_axle_m
    corners = np.array([[a, b], [-a, b], [-a, -b], [a, -b], [a, b]])
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    return corners @ np.array([[c, s], [-s, c]]) + (pose.x_m, pose.y_m)


class SeriesStream:
    """A run's series sent while it runs: fed every tick (the loop's sink), buffered, and
    sent as columns every ``chunk_s`` of run time; ``close()`` sends the rest.

    The values are those ``log_run_columns`` would send for the whole log. Ticks carry the
    newest camera frame's index (``set_frame``) on ``frame``. ``live``: a viewer watches,
    chunks of ``STREAM_CHUNK_S``; else of ``FILE_CHUNK_S`` (``chunk_s`` overrides both).

    With a camera (``per_frame``), the camera view feeds the floor's R, P and robot per
    frame (``add_floor``) and the chunks are sent from there: from the camera's thread in a
    live run, so a tick of the torque loop only appends to a buffer and never waits for
    rerun (a chunk costs ~2 ms, a tick period is 5 ms). Without one, the floor is sampled
    from the ticks every ``FLOOR_SAMPLE_S`` and the ticks send the chunks. The floor's
    samples go with the series' chunks: a few rows per chunk cost far less in the
    recording than a message per frame.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        d_m: float,
        half_axle_m: float,
        per_frame: bool,
        live: bool,
        chunk_s: float | None = None,
    ) -> None:
        self.rec, self.d_m, self.half_axle_m = rec, d_m, half_axle_m
        self.per_frame = per_frame
        self.chunk_s = chunk_s if chunk_s is not None else STREAM_CHUNK_S if live else FILE_CHUNK_S
        self._lock = threading.Lock()  # the buffers: ticks and frames come from two threads
        self._rows: dict[str, list[float]] = {c: [] for c in ("t_s", *_TICK_COLUMNS)}
        self._frames: list[int] = []
        self._frame: int | None = None
        self._next_floor_s = -math.inf
        # (t, frame or -1, x_r, y_r, x, y, heading) per floor sample
        self._floor: list[tuple[float, int, float, float, float, float, float]] = []
        # (t, frame, position σ [mm], heading σ [deg]) per frame whose pose has one
        self._sigma: list[tuple[float, int, float, float]] = []

    def set_frame(self, index: int) -> None:
        """The newest camera frame's index (called per frame, before its ticks)."""
        self._frame = index

    def add_floor(
        self,
        t_s: float,
        frame: int | None,
        r_xy_m: tuple[float, float],
        pose: Pose | None,
        sigma: tuple[float, float] | None = None,
    ) -> None:
        """R and the measured pose (None: not seen) at ``t_s``, for the floor view, and the
        pose's 1-σ (position [mm], heading [deg]) for the error plots (POSE_SIGMA_SERIES);
        with ``per_frame``, sends the buffer once it spans ``chunk_s``. (The σ went as two
        messages a frame before: 0.35 ms a frame, a tenth of a sim's logging.)"""
        x, y, h = (math.nan,) * 3 if pose is None else (pose.x_m, pose.y_m, pose.heading_rad)
        index = -1 if frame is None else frame
        with self._lock:
            self._floor.append((t_s, index, *r_xy_m, x, y, h))
            if sigma is not None:
                self._sigma.append((t_s, index, *sigma))
        if self.per_frame:
            self._flush_if_due()

    def __call__(self, tick: TickRecord) -> None:
        with self._lock:
            for c, values in self._rows.items():
                values.append(getattr(tick, c))
            self._frames.append(-1 if self._frame is None else self._frame)
        if self.per_frame:
            return
        if tick.t_s >= self._next_floor_s:
            self._next_floor_s = tick.t_s + FLOOR_SAMPLE_S
            pose = Pose(tick.x_m, tick.y_m, tick.heading_rad)
            self.add_floor(tick.t_s, None, (tick.xr_m, tick.yr_m), pose)
        self._flush_if_due()

    def _flush_if_due(self) -> None:
        t = self._rows["t_s"]
        if t and t[-1] - t[0] >= self.chunk_s:
            self.flush()

    def flush(self) -> None:
        """Send what is buffered."""
        with self._lock:  # take the buffers; send outside the lock, ticks go on meanwhile
            rows, self._rows = self._rows, {c: [] for c in self._rows}
            frames, self._frames = self._frames, []
            floor, self._floor = self._floor, []
            sigma, self._sigma = self._sigma, []
        if rows["t_s"]:
            cols = {c: np.asarray(v, dtype=float) for c, v in rows.items()}
            _send_series(self.rec, cols, _frames_or_none(frames))
        if floor:
            f = np.asarray(floor, dtype=float)
            frame = _frames_or_none(f[:, 1].astype(np.int64).tolist())
            _send_floor(self.rec, f[:, 0], frame, f[:, 2:4], f[:, 4:7], self.d_m, self.half_axle_m)
        if sigma:
            g = np.asarray(sigma, dtype=float)
            times = _time_columns(g[:, 0], _frames_or_none(g[:, 1].astype(np.int64).tolist()))
            for entity, values in zip(POSE_SIGMA_SERIES, (g[:, 2], g[:, 3]), strict=True):
                self.rec.send_columns(
                    entity, indexes=times, columns=rr.Scalars.columns(scalars=values)
                )

    def close(self) -> None:
        self.flush()


def _frames_or_none(frames: list[int]) -> np.ndarray | None:
    """A chunk's ``frame`` column, or None when some row precedes every frame (a row with
    no frame cannot be on that timeline; in sim the first frame comes at t = 0)."""
    if not frames or min(frames) < 0:
        return None
    return np.asarray(frames, dtype=np.int64)


def log_run_columns(
    rec: rr.RecordingStream,
    cols: dict[str, np.ndarray],
    path: ReferencePath,
    *,
    d_m: float,
    half_axle_m: float,
    latency_s: dict[str, list[float]] | None = None,
) -> None:
    """Send a whole run's log at once (fast: no per-tick calls), then ``log_run_end``.

    R, P and the robot are drawn every ``FLOOR_SAMPLE_S`` on ``time`` (a log has no frames).
    """
    _send_series(rec, cols)
    t = np.asarray(cols["t_s"], dtype=float)
    if len(t):
        # the first tick of every FLOOR_SAMPLE_S slot, as SeriesStream picks them
        picks, next_s = [], -math.inf
        for i, ti in enumerate(t):
            if ti >= next_s:
                picks.append(i)
                next_s = ti + FLOOR_SAMPLE_S
        i = np.asarray(picks)
        _send_floor(
            rec,
            t[i],
            None,
            np.column_stack([cols["xr_m"][i], cols["yr_m"][i]]),
            np.column_stack([cols["x_m"][i], cols["y_m"][i], cols["heading_rad"][i]]),
            d_m,
            half_axle_m,
        )
    log_run_end(rec, cols, path, latency_s=latency_s)


def log_run_end(
    rec: rr.RecordingStream,
    cols: dict[str, np.ndarray],
    path: ReferencePath,
    *,
    latency_s: dict[str, list[float]] | None = None,
) -> None:
    """What only the whole run gives: the path it was scored against, the axle centre's
    track, the floor grid over both and the latency chain of every frame."""
    log_path(rec, path.points_m)
    x, y, _, _, _, _ = robot_track(cols, 0.0)  # the axle centre's track
    track = np.column_stack([x, y])
    track = track[np.all(np.isfinite(track), axis=1)]
    rec.log(
        "floor/track",
        rr.LineStrips2D([track], radii=0.0015, colors=[palette.TRACK], draw_order=5.0),
        static=True,
    )
    _log_grid(rec, np.vstack([path.points_m, track]) if len(track) else path.points_m)
    if latency_s:
        log_latency_chain(rec, latency_s)


def log_latency_chain(rec: rr.RecordingStream, latency_s: dict[str, list[float]]) -> None:
    """Each frame's latency stages [ms] at the time its first command was computed."""
    t = np.asarray(latency_s.get("t_command_s", []), dtype=float)
    stages = ("exposure_to_grab", "grab_to_pose", "pose_to_command")
    n = min([len(t)] + [len(latency_s.get(k, [])) for k in stages])
    if n == 0:
        return
    values = {k: np.asarray(latency_s[k][:n], dtype=float) for k in stages}
    values["total"] = sum(values.values())
    times = _time_columns(t[:n], None)
    for key, (entity, _) in LATENCY_SERIES.items():
        rec.send_columns(
            entity, indexes=times, columns=rr.Scalars.columns(scalars=values[key] * MM)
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
    # OpenCV's libjpeg-turbo straight from BGR: a third of rr.Image.compress's cost (colour
    # swap, then PIL), which was most of what a logged frame cost the sim
    ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise RuntimeError("OpenCV could not encode a camera frame as JPEG")
    rec.log("camera/image", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
    if marker_px is not None:
        quad = np.vstack([marker_px, marker_px[:1]]) * scale
        rec.log("camera/image/marker", rr.LineStrips2D([quad], colors=[palette.MARKER]))
    else:
        rec.log("camera/image/marker", rr.Clear(recursive=False))
    for name, pt, colour, radius, order in (
        ("R", r_px, palette.REFERENCE_R, IMAGE_R_RADIUS_PX, 20.0),
        ("P", p_px, palette.TRACKING_P, IMAGE_P_RADIUS_PX, 21.0),
    ):
        if pt is not None and np.all(np.isfinite(pt)):
            rec.log(
                f"camera/image/{name}",
                rr.Points2D(
                    [np.asarray(pt) * scale], radii=radius, colors=[colour], draw_order=order
                ),
            )
        else:
            rec.log(f"camera/image/{name}", rr.Clear(recursive=False))


def log_image_path(rec: rr.RecordingStream, path_px: np.ndarray, scale: float = 0.5) -> None:
    """The detected path drawn on the camera image (static: detected once)."""
    pts = np.asarray(path_px, dtype=float)
    pts = pts[np.all(np.isfinite(pts), axis=1)] * scale
    rec.log(
        "camera/image/path",
        rr.LineStrips2D([pts], colors=[palette.PATH_DETECTED], draw_order=10.0),
        static=True,
    )


def log_other_pieces(
    rec: rr.RecordingStream,
    pieces_m: tuple[np.ndarray, ...],
    pieces_px: list[np.ndarray],
    scale: float = 0.5,
) -> None:
    """Tape vision saw beside the path and did not follow (a distractor strip, a cable, the
    other strand of a crossing), on the floor and on the camera image (static)."""
    if not pieces_m:
        return
    rec.log(
        "floor/path/others",
        rr.LineStrips2D(
            [np.asarray(p) for p in pieces_m],
            radii=0.002,
            colors=[palette.PATH_OTHERS],
            draw_order=1.0,
        ),
        static=True,
    )
    strips = []
    for px in pieces_px:
        pts = np.asarray(px, dtype=float)
        strips.append(pts[np.all(np.isfinite(pts), axis=1)] * scale)
    rec.log(
        "camera/image/path/others",
        rr.LineStrips2D(strips, colors=[palette.PATH_OTHERS], draw_order=10.0),
        static=True,
    )


def close(rec: rr.RecordingStream) -> None:
    """Flush everything to the sinks. A live viewer that went away (or never came up: no
    display) must not cost the run its ending; the file sink is flushed regardless.

    A recording file its writer cannot finish (a full disk, a file size limit) is a
    UserError: rerun's writer thread stops on the OS error (it logs it), and disconnecting,
    or rerun's own exit handler, then waits for that thread for ever (`sim --out` on a full
    disk hung and ignored Ctrl-C). Written to a file only, a flush that times out while the
    file has stopped growing is that case; a slow disk's file still grows, and is waited for.
    """
    path = _UNCLOSED.pop(rec, None)
    size = -1
    for _ in range(FILE_FLUSH_TRIES):
        try:
            rec.flush(timeout_sec=2.0)
            break
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if path is None:
                print(f"wmrtrack: live viewer unreachable ({first})", file=sys.stderr)
                break
            grown = _file_size(path)
            if grown == size:
                _abandon(rec)
                raise UserError(
                    f"{path.name} could not be written in full (rerun's writer stopped, see "
                    "above; is the disk full?)"
                ) from None
            size = grown
    rec.disconnect()


@atexit.register
def close_unclosed() -> None:
    """Close the streams a failed command left open (see _UNCLOSED), quietly: the command
    has already said what went wrong."""
    for rec in list(_UNCLOSED):
        with contextlib.suppress(Exception):
            close(rec)


def abandoned() -> bool:
    """Whether a stream's writer died in this process (see _abandon)."""
    return bool(_ABANDONED)


class _AbandonedRecording(rr.RecordingStream):
    """A stream whose writer died: its native side is never dropped (see _abandon)."""

    def __del__(self) -> None:
        pass


def _abandon(rec: rr.RecordingStream) -> None:
    """Never wait for a dead file writer: disconnecting, the stream's __del__ (it sweeps
    orphaned recordings, which disconnects them) and rerun's exit handler all would, for
    ever. The native recording is left to the process's exit."""
    rr.unregister_shutdown()
    rec.__class__ = _AbandonedRecording
    _ABANDONED.append(rec)


def _file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return -2
