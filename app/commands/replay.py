"""`wmrtrack replay`: a recorded run (or a video) back through perception and control."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wmrtrack.app import report
from wmrtrack.app.config import RANGES, add_config_arguments, load_config, ranged, with_video_rate
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import OutputFolder
from wmrtrack.app.perception import Perception
from wmrtrack.app.recording import RecordingError, RecordingReader
from wmrtrack.app.replay import (
    CHECK_TOLERANCE,
    LOSSY_TOLERANCE_SCALE,
    check_against,
    replay,
    replay_video,
)
from wmrtrack.app.runlog import RunLogError, RunLogWriter, read_run_log
from wmrtrack.app.session import CALIBRATION_FILE
from wmrtrack.app.summary import control_summary
from wmrtrack.app.vision_log import PATH_CSV, VISION_CSV, VisionLog, write_path_csv
from wmrtrack.calibration.calib_file import load_calibration
from wmrtrack.calibration.errors import CalibrationError

EXIT_DIVERGED = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="re-run perception and control over a recording")
    p.add_argument("source", type=Path, metavar="DIR|VIDEO", help="a recording folder or video")
    p.add_argument("--calib", type=Path, help="calibration file (default: the recording's own)")
    p.add_argument("--out", type=Path, help="output folder (default: out/replay-<name>)")
    add_config_arguments(p, "the recording's configuration")
    p.add_argument(
        "--check", action="store_true", help="compare with the recorded log; exit 1 if they diverge"
    )
    p.add_argument(
        "--fps",
        type=ranged(RANGES["rates.camera_hz"]),
        help="bare video only: its frame rate when the container's is missing or wrong, "
        f"{RANGES['rates.camera_hz']}",
    )
    p.add_argument("--no-plots", action="store_true", help="skip plots/")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _replay_video(args: argparse.Namespace, folder: OutputFolder) -> int:
    """A bare video: no log, no recorded config; --calib is required."""
    from wmrtrack.drivers.camera import CameraError
    from wmrtrack.drivers.video_file import VideoFileSource

    if args.check:
        raise UserError("--check needs a recording folder (a bare video has no log to compare)")
    if args.calib is None:
        raise UserError("replaying a bare video needs --calib FILE")
    cfg = load_config(args.config, args.overrides)
    try:
        calib = load_calibration(args.calib)
        camera = calib.camera_model()
        # the video's own time axis: the container's rate unless --fps says otherwise
        frames = VideoFileSource(args.source, fps=args.fps)
    except (CalibrationError, CameraError) as exc:
        raise UserError(str(exc)) from None
    # the loop's frame period (stall detection, the end-of-video tick) follows the video
    try:
        cfg = with_video_rate(cfg, frames.fps, args.source, "; give --fps")
    except UserError:
        frames.close()
        raise
    out = folder.path
    log = RunLogWriter(out / "log.csv")
    seen = VisionLog(out / VISION_CSV)
    wall0 = time.perf_counter()
    try:
        result = replay_video(
            frames, cfg, Perception(camera, cfg, calib.covariance), sink=log, on_vision=seen.add
        )
    finally:
        log.close()
        seen.close()
        frames.close()
    write_path_csv(out / PATH_CSV, result.line.points_m)
    wall = time.perf_counter() - wall0
    cols = read_run_log(out / "log.csv")
    summary = {
        "mode": "replay",
        "source": str(args.source),
        "frames": result.frames,
        "fps": frames.fps,
        "telemetry": "none in a bare video: the robot is assumed to follow v_p, ω_p exactly",
        "wall_s": round(wall, 4),
        **control_summary(cols, result.path, cfg.reference, cfg.robot.point_offset_m),
        "stop_reason": result.stop_reason,
    }
    # a video cut short replays up to its cut (like a killed recording), and says so: half
    # an MJPG file replayed 31 of its 61 frames, exit 0, without a word
    cut = frames.cut_short()
    if cut:
        summary["video_cut_short"] = cut
        print(f"replay: {cut}", file=sys.stderr)
    report.write_outputs(
        out,
        summary,
        cols,
        result.path,
        cfg.robot.point_offset_m,
        half_axle_m=cfg.robot.half_axle_m,
        plots=not args.no_plots,
    )
    if not args.quiet:
        print(
            f"replayed {result.frames} frames of {args.source} in {wall:.2f} s; "
            f"stop: {result.stop_reason}; wrote {folder.shown}"
        )
    return 0


class _FrameProgress:
    """A progress line with frames/s, shown on stderr for replays longer than a second."""

    def __init__(self, quiet: bool) -> None:
        # the label says "done/total frames": the bar's own "(… s)" read frames as seconds
        self._bar = report.Progress("replay", quiet, unit=None)
        self._t0 = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        fps = done / max(time.perf_counter() - self._t0, 1e-9)
        self._bar.label = f"replay {done}/{total} frames, {fps:.0f} frames/s"
        self._bar(done, total)

    def finish(self) -> None:
        self._bar.finish()


def run(args: argparse.Namespace) -> int:
    # a damaged recording or log is the user's input: one line, exit 2, naming the file
    try:
        return _run(args)
    except (RecordingError, RunLogError, CalibrationError) as exc:
        raise UserError(str(exc)) from None


def _run(args: argparse.Namespace) -> int:
    src = args.source
    name = src.stem if src.is_file() else src.resolve().name
    inputs = [
        (src, "the recording being replayed" if src.is_dir() else "the video being replayed"),
        (args.calib, "the --calib file"),
        (args.config, "the --config file"),
    ]
    # the outputs appear in OUT only once the replay is complete (see app/outputs.py)
    with OutputFolder(args.out or Path("out") / f"replay-{name}", "replay", inputs=inputs) as f:
        if src.is_file():
            return _replay_video(args, f)
        if args.fps is not None:
            raise UserError("--fps is for a bare video; a recording keeps its frame times")
        return _replay_recording(args, f)


def _replay_recording(args: argparse.Namespace, folder: OutputFolder) -> int:
    src = args.source
    try:
        reader = RecordingReader(src)
    except RecordingError as exc:
        raise UserError(str(exc)) from None
    cfg = load_config(
        args.config, args.overrides, base=reader.config(), base_name=str(src / "config.json")
    )
    calib_path = args.calib or src / CALIBRATION_FILE
    try:
        calib = load_calibration(calib_path)
        camera = calib.camera_model()
    except CalibrationError as exc:
        raise UserError(str(exc)) from None
    out = folder.path
    log_path = out / "log.csv"
    if args.check and not reader.has_log:
        raise UserError(f"{src}: --check needs the recorded log.csv, and there is none")
    perception = Perception(camera, cfg, calib.covariance)
    progress = _FrameProgress(args.quiet)
    log = RunLogWriter(log_path)
    seen = VisionLog(out / VISION_CSV)
    wall0 = time.perf_counter()
    try:
        result = replay(reader, cfg, perception, sink=log, progress=progress, on_vision=seen.add)
    finally:
        log.close()
        seen.close()
        progress.finish()
    write_path_csv(out / PATH_CSV, result.line.points_m)
    wall = time.perf_counter() - wall0
    cols = read_run_log(log_path)
    summary = {
        "mode": "replay",
        "source": str(src),
        "frames": result.frames,
        "recording_complete": reader.complete,
        "wall_s": round(wall, 4),
        "frames_per_s": round(result.frames / wall, 2) if wall > 0 else None,
        **control_summary(cols, result.path, cfg.reference, cfg.robot.point_offset_m),
        "stop_reason": result.stop_reason,
        # frames of a jpg recording where vision decided otherwise than the run: followed
        # the run there (app/replay.follows_the_run)
        "frames_following_the_run": list(result.overruled),
    }
    problems: list[str] = []
    if args.check:
        lossy = reader.marker.get("image_format", "png") != "png"
        scale = LOSSY_TOLERANCE_SCALE if lossy else 1.0
        # a recording never closed (the run was killed) holds its frames up to the last one
        # flushed: compared up to it, where the replay had what the run had
        until = None
        if not reader.complete and reader.rows:
            until = reader.rows[-1].t_processed_s
        problems = check_against(log_path, reader.log_path, scale, until_s=until)
        summary["check"] = {
            "passed": not problems,
            "divergences": problems,
            "tolerance": {k: v * scale for k, v in CHECK_TOLERANCE.items()},
            "compared_until_s": until,
        }
        if until is not None and not args.quiet:
            print(
                f"replay --check: {src} was not closed (the run was cut short): compared up to "
                f"its last frame on disk, at t = {until:.3f} s"
            )
    report.write_outputs(
        out,
        summary,
        cols,
        result.path,
        cfg.robot.point_offset_m,
        half_axle_m=cfg.robot.half_axle_m,
        plots=not args.no_plots,
    )
    if not args.quiet:
        print(
            f"replayed {result.frames} frames of {src} in {wall:.2f} s "
            f"({summary['frames_per_s']} frames/s); stop: {result.stop_reason}"
        )
        shown = folder.shown
        print(
            f"wrote {shown / 'summary.json'}, {shown / 'log.csv'}, {shown / VISION_CSV}, "
            f"{shown / PATH_CSV}, {shown / 'recording.rrd'}"
        )
    if result.overruled and not args.quiet:
        shown_ids = ", ".join(str(i) for i in result.overruled[:10])
        more = ", …" if len(result.overruled) > 10 else ""
        print(
            f"replay: {len(result.overruled)} frame(s) where vision on the recorded jpg decided "
            f"otherwise than the run (frames {shown_ids}{more}): the run's decision was followed"
        )
    if problems:
        for p in problems:
            print(f"replay --check: {p}", file=sys.stderr)
        return EXIT_DIVERGED
    if args.check and not args.quiet:
        print("replay --check: outputs match the recording within tolerance")
    return 0
