"""Offline replay of a recording through the real perception and control code.

Open loop: the recorded frames go through vision and the outer law at the times they were
processed, the recorded wheel speeds through the inner law at the times they arrived; the
torques go nowhere. Nothing reads a clock, so the same recording gives a byte-identical log
every time. ``check_against`` compares the result with the recorded log (openpilot's
"process replay"): a change in perception or control shows up as a divergence.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.config import Config, short_repr
from wmrtrack.app.errors import UserError
from wmrtrack.app.loop import PoseMeasurement, TickRecord, TrackingLoop
from wmrtrack.app.perception import FrameResult, Perception
from wmrtrack.app.recording import (
    RecordingError,
    RecordingReader,
    check_image,
    check_image_size,
)
from wmrtrack.app.runlog import read_run_log
from wmrtrack.control.excitation import Excitation
from wmrtrack.control.path import ReferencePath
from wmrtrack.drivers.interfaces import Frame, Telemetry
from wmrtrack.vision.path_line import PathDetectionError, PathLine

SURVEY_IMAGE = "survey.png"
RUN_FILE = "run"  # run.json: start time and where the robot stood when the path was found


class ReplayLink:
    """A MotorLink whose torques go nowhere: replay is open loop."""

    def __init__(self) -> None:
        self.armed = False
        self.sent = 0

    def arm(self) -> None:
        self.armed = True

    def send_torque(self, tau_r_nm: float, tau_l_nm: float) -> bool:
        self.sent += 1
        return self.armed

    def telemetry(self) -> Telemetry | None:
        return None

    def stop(self) -> None:
        self.armed = False


@dataclass(frozen=True)
class ReplayResult:
    """How a replay ended; its ticks went to the sink (the log). ``overruled``: frames of a
    lossy recording where vision on the recorded image decided otherwise than the run did
    (see ``follows_the_run``), by index; the replay took the run's decision there."""

    stop_reason: str
    frames: int
    path: ReferencePath
    line: PathLine
    overruled: tuple[int, ...] = ()


def follows_the_run(reader: RecordingReader) -> bool:
    """Whether a replay takes the run's own decision (pose used, or none) on a frame where
    vision on the recorded image decides otherwise.

    Only for lossy (jpg) recordings that kept each frame's pose (format 2): their images
    are not the pixels the run saw, and a frame at the edge of a quality limit can go either
    way (seen: one frame of 300 the run refused, edge refinement failed, whose jpg detects
    cleanly; replayed on vision's own answer, e1 then differs by 0.8 mm for the next 12
    ticks). Poses of frames both accept are still vision's on the recorded image, so a
    change in vision or control still shows. A png recording holds the run's pixels: there,
    any other decision is a divergence, and the replay reports it.
    """
    lossy = reader.marker.get("image_format", "png") != "png"
    return lossy and reader.marker.get("version", 1) >= 2


def _telemetry_events(log: dict[str, np.ndarray]) -> Iterator[tuple[float, int, Telemetry | None]]:
    for t, wr, wl in zip(log["t_s"], log["wheel_r_radps"], log["wheel_l_radps"], strict=True):
        tel = None
        if math.isfinite(wr) and math.isfinite(wl):
            tel = Telemetry(float(t), float(t), float(wr), float(wl), armed=True)
        yield float(t), 1, tel


def frame_events(
    reader: RecordingReader, size: tuple[int, int]
) -> Iterator[tuple[float, int, Frame]]:
    """(t_processed_s, 0, frame) per recorded frame, each checked against the calibration's
    image ``size``; RecordingError for a damaged frame or one vision cannot take."""
    times = reader.frame_times()
    source = reader.frames()
    for frame, t_proc in zip(source, times.t_processed_s, strict=False):
        check_image(frame.image, source.last_file)
        check_image_size(frame.image, size, source.last_file)
        yield float(t_proc), 0, frame


def recorded_log(reader: RecordingReader) -> dict[str, np.ndarray]:
    """The recording's log.csv, whose wheel speeds drive the inner law of the replay.

    Raises
    ------
    RecordingError
        No log.csv, or one without a single tick: the replay would produce nothing.
    RunLogError
        A damaged log.csv.
    """
    if not reader.has_log:
        raise RecordingError(f"{reader.log_path}: missing (replay needs the recorded ticks)")
    log = read_run_log(reader.log_path)
    if not len(log["t_s"]):
        raise RecordingError(f"{reader.log_path}: no ticks (the run ended before its first one)")
    return log


@dataclass(frozen=True)
class RunInfo:
    """run.json: when the run started and where the robot stood when the path was found."""

    t_start_s: float | None = None
    start_near_xy_m: tuple[float, float] | None = None


def read_run_info(reader: RecordingReader) -> RunInfo:
    """run.json, checked: absent is fine, wrong types are a RecordingError naming the key."""
    raw = reader.read_json(RUN_FILE)
    path = reader.folder / f"{RUN_FILE}.json"
    if raw is None:
        return RunInfo()
    if not isinstance(raw, dict):
        raise RecordingError(f"{path}: expected a JSON object, got {type(raw).__name__}")

    def finite(v: object) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    t0 = raw.get("t_start_s")
    if t0 is not None and not finite(t0):
        raise RecordingError(f"{path}: t_start_s: expected a finite number, got {short_repr(t0)}")
    near = raw.get("start_near_xy_m")
    if near is not None and not (
        isinstance(near, list) and len(near) == 2 and all(finite(v) for v in near)
    ):
        raise RecordingError(
            f"{path}: start_near_xy_m: expected [x, y] in metres, got {short_repr(near)}"
        )
    return RunInfo(
        None if t0 is None else float(t0),
        None if near is None else (float(near[0]), float(near[1])),
    )


def read_excitation(reader: RecordingReader) -> Excitation | None:
    """excitation.json of an `--excite` run (None for a tracking run), checked."""
    raw = reader.read_json("excitation")
    if raw is None:
        return None
    path = reader.folder / "excitation.json"
    try:
        e = Excitation(**raw)
        values = (e.seconds, e.torque_nm, e.radius_m)
        if not all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in values):
            raise ValueError("seconds, torque_nm and radius_m must be finite and > 0")
        if not isinstance(e.seed, int):
            raise ValueError("seed must be an integer")
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: {exc}") from None
    return e


def survey_path(reader: RecordingReader, perception: Perception, near_xy_m) -> PathLine:
    """The path from the recording's survey image (or, without one, its first frame)."""
    image, in_view = None, False
    size = perception.camera.image_size
    for name in (SURVEY_IMAGE, SURVEY_IMAGE.replace(".png", ".jpg")):
        survey = reader.folder / name
        if survey.exists():
            if not survey.is_file():
                raise RecordingError(f"{survey}: not a regular file")
            image = cv2.imread(str(survey), cv2.IMREAD_COLOR)
            if image is None:
                raise RecordingError(f"{survey}: not a readable image")
            check_image_size(image, size, survey)
            break
    if image is None:
        source = reader.frames()
        first = source.read()
        if first is None:
            raise UserError(f"{reader.folder}: the recording holds no frames")
        check_image(first.image, source.last_file)
        check_image_size(first.image, size, source.last_file)
        image, in_view = first.image, True
    try:
        return perception.find_path(image, near_xy_m, robot_in_view=in_view)
    except PathDetectionError as exc:
        raise UserError(f"{reader.folder}: no usable path in the survey image: {exc}", 3) from None


def replay(
    reader: RecordingReader,
    cfg: Config,
    perception: Perception,
    sink: Callable[[TickRecord], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
    on_vision: Callable[[Frame, FrameResult], None] | None = None,
) -> ReplayResult:
    """Re-run perception and control over a recording (see the module docstring);
    ``on_vision`` sees what vision made of each recorded frame."""
    run = read_run_info(reader)
    line = survey_path(reader, perception, run.start_near_xy_m)
    path = perception.reference_path(line)
    loop = TrackingLoop(cfg, path, ReplayLink(), sink=sink, excitation=read_excitation(reader))
    log = recorded_log(reader)
    frames = frame_events(reader, perception.camera.image_size)
    first = next(frames, None)
    if first is None:
        raise UserError(f"{reader.folder}: the recording holds no frames")
    t_start = run.t_start_s if run.t_start_s is not None else first[0]
    # frames whose image the recorder dropped: the pose the run measured on them
    dropped = [
        (r.t_processed_s, 0, None if r.pose is None else PoseMeasurement(r.pose, r.t_capture_s))
        for r in reader.dropped()
    ]
    events = [iter([first]), frames, iter(dropped)]
    events.append(_telemetry_events(log))
    # the run's decision per recorded frame (its index → the pose it used, or None)
    run_used = {r.index: r.pose for r in reader.rows if r.file} if follows_the_run(reader) else {}
    overruled: list[int] = []
    loop.start(t_start)
    n_frames, total = 0, len(reader)
    # frames before telemetry at equal times: the order the simulator delivers them in
    for t, kind, item in heapq.merge(*events, key=lambda e: (e[0], e[1])):
        if not loop.running:
            break
        if kind == 0:
            n_frames += 1
            if isinstance(item, Frame):
                seen = perception.locate(item)
                meas = seen.measurement
                if on_vision is not None:
                    on_vision(item, seen)
                if item.index in run_used and (meas is None) != (run_used[item.index] is None):
                    overruled.append(item.index)
                    pose = run_used[item.index]
                    meas = None if pose is None else PoseMeasurement(pose, item.t_s)
            else:
                meas = item
            loop.on_frame(meas, t)
            if progress is not None:
                progress(n_frames, total)
        else:
            loop.on_telemetry(item, t)
    if loop.running:
        loop.stop("end_of_recording")
    reason = loop.stop_reason or "end_of_recording"
    return ReplayResult(reason, n_frames, path, line, tuple(overruled))


def replay_video(
    frames,
    cfg: Config,
    perception: Perception,
    sink: Callable[[TickRecord], None] | None = None,
    on_vision: Callable[[Frame, FrameResult], None] | None = None,
) -> ReplayResult:
    """Replay a bare video (no log): open loop with no wheel speeds at all.

    The inner law still needs a measured twist, so the robot is assumed to do exactly what
    it was told: between frames, telemetry ticks at the configured rate report the wheel
    speeds of the latest (v_p, ω_p) (eq. 18). The torques are then those of a perfectly
    tracking robot; the errors and commands are what vision and eq. 23 make of the video.
    The path comes from the first frame, with the robot masked out of the tape search.
    """
    from wmrtrack.control.laws import wheel_speeds_from_twist

    first = frames.read()
    if first is None:
        raise UserError("the video holds no frames")
    check_image(first.image, "the video")
    check_image_size(first.image, perception.camera.image_size, "the video")
    robot = perception.locate(first).detection
    if robot is None:
        raise UserError(
            "no marker in the video's first frame: cannot tell where the path starts", 3
        )
    try:
        line = perception.find_path(first.image, (robot.pose.x_m, robot.pose.y_m), True)
    except PathDetectionError as exc:
        raise UserError(f"no usable path in the video's first frame: {exc}", 3) from None
    path = perception.reference_path(line)
    perception.reset()
    loop = TrackingLoop(cfg, path, ReplayLink(), sink=sink)
    tel_dt = 1.0 / cfg.rates.telemetry_hz
    loop.start(first.t_s)
    frame, n, t_tel = first, 0, first.t_s
    while frame is not None and loop.running:
        n += 1
        seen = perception.locate(frame)
        if on_vision is not None:
            on_vision(frame, seen)
        loop.on_frame(seen.measurement, frame.t_s)
        nxt = frames.read()
        if nxt is not None:
            check_image_size(
                nxt.image, perception.camera.image_size, f"the video frame {nxt.index}"
            )
        t_end = nxt.t_s if nxt is not None else frame.t_s + 1.0 / cfg.rates.camera_hz
        while t_tel < t_end and loop.running:
            w = wheel_speeds_from_twist(loop.command, cfg.robot)
            loop.on_telemetry(Telemetry(t_tel, t_tel, w.right_radps, w.left_radps, True), t_tel)
            t_tel += tel_dt
        frame = nxt
    if loop.running:
        loop.stop("end_of_recording")
    return ReplayResult(loop.stop_reason or "end_of_recording", n, path, line)


# tolerances of --check: per column, the largest absolute difference allowed
CHECK_TOLERANCE = {
    "s_m": 1e-4,  # where R was: the loop's start time as recorded
    "e1_m": 1e-4,  # 0.1 mm
    "e2_m": 1e-4,
    "e3_rad": math.radians(0.05),
    "v_p_mps": 1e-3,  # 1 mm/s
    "omega_p_radps": 0.01,
    "tau_r_nm": 0.01,
    "tau_l_nm": 0.01,
}


LOSSY_TOLERANCE_SCALE = 3.0  # jpg frames are not the pixels the run saw: vision differs a little


def check_against(
    new_log: Path, recorded_log: Path, scale: float = 1.0, until_s: float | None = None
) -> list[str]:
    """Divergences between a replayed and a recorded log (empty: they agree).

    ``scale`` multiplies every tolerance (LOSSY_TOLERANCE_SCALE for jpg recordings).
    ``until_s``: compare the ticks up to this time only (a recording cut short: past its
    last frame on disk the replay has no frames, where the run had them).
    """
    new, old = read_run_log(new_log), read_run_log(recorded_log)
    if until_s is not None:
        new = {k: v[new["t_s"] <= until_s] for k, v in new.items()}
        old = {k: v[old["t_s"] <= until_s] for k, v in old.items()}
    n = min(len(new["t_s"]), len(old["t_s"]))
    problems = []
    if n == 0:
        return ["no ticks to compare"]
    if len(new["t_s"]) != len(old["t_s"]):
        # a replay that stops early (or runs on) took another decision than the run did
        problems.append(
            f"the replay has {len(new['t_s'])} ticks, the recording {len(old['t_s'])}: "
            "it stopped at another time"
        )
    if not np.allclose(new["t_s"][:n], old["t_s"][:n], rtol=0, atol=1e-9):
        problems.append("tick times differ: the replay did not follow the recorded telemetry")
    for col, tol0 in CHECK_TOLERANCE.items():
        tol = tol0 * scale
        a, b = new[col][:n], old[col][:n]
        both = np.isfinite(a) & np.isfinite(b)
        if np.any(np.isfinite(a) != np.isfinite(b)):
            problems.append(f"{col}: defined in one log and not the other")
        diff = np.abs(a[both] - b[both])
        if len(diff) and diff.max() > tol:
            i = int(np.argmax(np.where(both, np.abs(a - b), -1)))
            problems.append(
                f"{col}: max |difference| {diff.max():.6g} > {tol:.3g} "
                f"(worst at t = {new['t_s'][i]:.3f} s)"
            )
    return problems
