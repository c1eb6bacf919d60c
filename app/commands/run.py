"""`wmrtrack run`: the live robot — camera (real, video, or synthetic), STM32 over serial.

Arms the board only once the path and the marker have been found, and, when the calibration
records fixed floor markers and they are in view, once they show that the camera has not
moved; every way out disarms.
Against `wmrtrack emulate --pty --scenario paper --pose-socket S` with `--camera synthetic
--pose-socket S` it runs end to end with no hardware.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

from wmrtrack.app import report
from wmrtrack.app.camera_view import CameraView
from wmrtrack.app.config import (
    Config,
    Range,
    add_config_arguments,
    add_controller_argument,
    assumed_latency_s,
    controller_overrides,
    load_config,
    ranged,
    viewer_url,
    with_assumed_latency,
    with_video_rate,
)
from wmrtrack.app.errors import EXIT_SAFETY_STOP, UserError
from wmrtrack.app.excite import add_excite_arguments, excitation_from_args
from wmrtrack.app.live import LiveRunner
from wmrtrack.app.loop import SAFETY_STOPS
from wmrtrack.app.outputs import OutputFolder
from wmrtrack.app.perception import Perception
from wmrtrack.app.runlog import RunLogWriter, TeeLog, read_run_log
from wmrtrack.app.summary import control_summary, latency_summary
from wmrtrack.app.vision_log import PATH_CSV, VISION_CSV, VisionLog, write_path_csv
from wmrtrack.control.path import Line, ReferencePath
from wmrtrack.vision.path_line import PathDetectionError

FIND_MARKER_TIMEOUT_S = 5.0
SECONDS_RANGE = Range(0.0, 86_400.0, "s", open_lo=True)  # a day: a run that ends
# 128 + the signal's number, as shells report a process the signal killed
SIGNAL_EXIT = {"interrupted": 130, "terminated": 143, "hangup": 129, "quit": 131}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="track the path on the real robot (or the emulator)")
    p.add_argument(
        "--camera",
        required=True,
        metavar="N|FILE|synthetic",
        help="camera index or device, a video file, or 'synthetic'",
    )
    p.add_argument("--port", required=True, help="serial port of the STM32 board")
    p.add_argument("--calib", type=Path, help="calibration file (required unless synthetic)")
    add_config_arguments(p)
    add_controller_argument(p)
    p.add_argument(
        "--survey",
        type=Path,
        help="image of the floor without the robot to find the path in "
        "(default: the first frame, with the robot masked out)",
    )
    p.add_argument(
        "--scenario", default="paper", help="synthetic camera only: the taped path to render"
    )
    p.add_argument(
        "--pose-socket",
        metavar="PATH",
        help="synthetic camera only: where `wmrtrack emulate` publishes the pose",
    )
    add_excite_arguments(p)
    p.add_argument("--record", type=Path, metavar="DIR", help="record the run for replay")
    p.add_argument("--out", type=Path, default=Path("out/run"), help="output folder")
    p.add_argument(
        "--seconds", type=ranged(SECONDS_RANGE), help=f"stop after this long, {SECONDS_RANGE}"
    )
    p.add_argument("--viewer", action="store_true", help="stream to a spawned rerun viewer")
    p.add_argument(
        "--connect", metavar="URL", type=viewer_url, help="stream to a running rerun viewer"
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _camera_model(args: argparse.Namespace, cfg: Config):
    from wmrtrack.calibration.calib_file import load_calibration
    from wmrtrack.calibration.errors import CalibrationError

    if args.calib is None:
        if args.camera != "synthetic":
            raise UserError("--calib FILE is required with a real camera")
        from wmrtrack.app.sim.camera import synthetic_camera_model

        return synthetic_camera_model(cfg)
    try:
        return load_calibration(args.calib).camera_model()
    except CalibrationError as exc:
        raise UserError(str(exc)) from None


def _check_floor_markers(args: argparse.Namespace, cfg: Config, camera, image) -> None:
    """Before arming: the fixed floor markers `calibrate floor` recorded, in the first frame,
    against the calibration. Beyond calibration.check_tolerance_mm the camera has moved and
    every pose would be off by as much: refuse (exit 2). None of them in view (the robot or
    a person over them, the camera turned far away): say so and go on, since the path and
    the marker were found and a recording still shows what happened."""
    from wmrtrack.app.camera_check import check_against_floor_markers, check_figures, marker_ids
    from wmrtrack.calibration.calib_file import load_calibration

    if args.calib is None:
        return
    markers = load_calibration(args.calib).floor_markers
    if markers is None:
        return
    r = check_against_floor_markers(camera, markers, image, cfg.calibration.check_tolerance_mm)
    if r is None:
        print(
            f"wmrtrack run: warning: none of the floor markers {marker_ids(markers.ids)} "
            f"recorded in {args.calib} is in view; the camera is not checked",
            file=sys.stderr,
        )
        return
    seen = marker_ids(i for i, _ in r.per_marker_mm)
    if r.moved:
        raise UserError(
            f"the camera has moved since it was calibrated (floor markers {seen}: "
            f"{check_figures(r)}); not arming: run `wmrtrack calibrate floor` again"
        )
    if not args.quiet:
        print(
            f"floor markers {seen}: camera unmoved ({r.floor_rms_mm:.2f} mm, "
            f"{r.reprojection_rms_px:.3f} px RMS)",
            file=sys.stderr,
        )


def _calibration_covariance(args: argparse.Namespace):
    """The calibration's covariance (None: synthetic camera, or a file without one)."""
    from wmrtrack.calibration.calib_file import load_calibration

    return None if args.calib is None else load_calibration(args.calib).covariance


def _frame_source(args, cfg, camera, stack: contextlib.ExitStack):
    """The camera; synthetic only: the scene (for a survey without the robot) and the
    emulator's true pose (to score the run, never to steer it)."""
    if args.camera == "synthetic":
        from wmrtrack.app.sim.camera import synthetic_scene
        from wmrtrack.app.sim.scenario import load_scenario
        from wmrtrack.drivers.sim.pose_channel import PoseSubscriber
        from wmrtrack.drivers.sim.synthetic_live import PacedSyntheticCamera

        if not args.pose_socket:
            raise UserError("--camera synthetic needs --pose-socket (see `wmrtrack emulate`)")
        scene = synthetic_scene(cfg, camera, load_scenario(args.scenario).path.points_m)
        sub = PoseSubscriber(args.pose_socket)
        stack.callback(sub.close)
        sim = cfg.sim
        camera_ = PacedSyntheticCamera(
            scene,
            sub.at,
            cfg.synthetic.fps,
            latency_s=sim.camera_latency_s,
            jitter_s=sim.frame_jitter_s,
            drop=sim.frame_drop,
            assumed_latency_s=assumed_latency_s(cfg, simulated=True),
            seed=sim.seed,
        )
        return camera_, scene, sub
    from wmrtrack.drivers.camera import CameraError, CameraSettings, LiveCamera, is_video_file

    c = cfg.camera
    if is_video_file(args.camera):
        # a video file stands in for the camera: it plays at its own rate and size. A file
        # that is not a video, or has no frame, is the user's to fix (exit 2, as replay
        # says it), not a camera that is not there (exit 4, "no such device")
        from wmrtrack.drivers.video_file import VideoFileSource

        try:
            VideoFileSource(args.camera).close()
        except CameraError as exc:
            raise UserError(str(exc)) from None
        settings = CameraSettings(args.camera)
    elif args.camera.isdigit() or args.camera.startswith("/dev/"):
        if tuple(camera.image_size) != (c.width, c.height):
            raise UserError(
                f"the calibration is for {camera.image_size[0]}x{camera.image_size[1]} "
                f"but the camera is set to {c.width}x{c.height} (camera.width, camera.height)"
            )
        settings = CameraSettings(args.camera, c.width, c.height, c.fps, c.exposure)
    else:
        raise UserError(f"--camera {args.camera}: no such video file (nor a camera index/device)")
    try:
        cam = LiveCamera(
            settings,
            stall_timeout_s=c.stall_timeout_s,
            latency_s=assumed_latency_s(cfg, simulated=False),
        )
    except CameraError as exc:
        raise UserError(str(exc), exit_code=4) from None
    stack.callback(cam.close)
    for warning in cam.warnings:
        print(f"wmrtrack run: warning: {warning}", file=sys.stderr)
    return cam, None, None


def _open_link(port: str, cfg: Config, stack: contextlib.ExitStack):
    from wmrtrack.drivers.link_host import HostConfig
    from wmrtrack.drivers.serial_link import (
        LinkUnavailable,
        NotASerialPort,
        SerialLink,
    )

    if not os.path.exists(port):
        raise UserError(f"no such serial port: {port}", exit_code=4)
    # the driver's own gate (no torque on stale telemetry) uses the loop's limit
    link = SerialLink(port, config=HostConfig(stale_after_s=cfg.safety.telemetry_stale_s))
    try:
        link.open()
        stack.callback(link.close)
        stack.callback(link.stop)  # runs first: zero torque and disarm before closing
        versions = link.hello()
    except NotASerialPort as exc:
        raise UserError(str(exc)) from None
    except LinkUnavailable as exc:
        raise UserError(str(exc), exit_code=4) from None
    link.clear_fault()  # a fault latched by an earlier session; arming comes later
    return link, versions


def _find_marker(frames, perception: Perception, image_size: tuple[int, int]):
    deadline = time.monotonic() + FIND_MARKER_TIMEOUT_S
    while time.monotonic() < deadline:
        frame = frames.read(timeout_s=0.2)
        if frame is None:
            failure = getattr(frames, "failure", None)
            if failure is not None:
                raise UserError(f"{failure}; not arming", 4)
            continue
        h, w = frame.image.shape[:2]
        if (w, h) != tuple(image_size):
            raise UserError(
                f"the camera delivers {w}x{h} images but the calibration is for "
                f"{image_size[0]}x{image_size[1]}; not arming"
            )
        result = perception.locate(frame)
        if result.measurement is not None:
            return frame, result.detection
    raise UserError(f"no marker seen within {FIND_MARKER_TIMEOUT_S:.0f} s; not arming", 3)


def run(args: argparse.Namespace) -> int:
    inputs = [
        (args.record, "the --record folder"),
        (args.calib, "the --calib file"),
        (args.config, "the --config file"),
        (args.survey, "the --survey image"),
    ]
    if args.survey is not None and not args.survey.is_file():
        # checked before any work: a FIFO there would block the decoder, and nothing is armed
        raise UserError(f"--survey {args.survey}: no such file (or not a regular file)")
    if args.record is not None:
        from wmrtrack.app.session import check_record_folder

        check_record_folder(args.record)
    if args.camera == "synthetic" and args.pose_socket:
        from wmrtrack.drivers.sim.pose_channel import PoseChannelError, check_socket_path

        try:
            check_socket_path(args.pose_socket)  # the subscriber replaces only a socket
        except PoseChannelError as exc:
            raise UserError(f"--pose-socket {exc}") from None
    # a live run cannot be repeated: once the robot drives, even a failed run publishes
    # its partial outputs (log.csv is written as it goes); see app/outputs.py
    with OutputFolder(args.out, "run", inputs=inputs) as folder:
        return _run(args, folder)


def _excite_line(pose):
    """The stand-in path of an --excite run: 0.1 m straight ahead, as vision gives lines."""
    import numpy as np

    from wmrtrack.vision.path_line import PathLine

    ahead = np.array([np.cos(pose.heading_rad), np.sin(pose.heading_rad)])
    start = np.array([pose.x_m, pose.y_m])
    return PathLine(np.array([start, start + 0.1 * ahead]), 0.1, (), 0.0)


def _run(args: argparse.Namespace, folder: OutputFolder) -> int:
    from wmrtrack.app import viz
    from wmrtrack.app.session import open_recorder, record_setup, record_start

    if args.seconds is not None and not args.seconds > 0:
        raise UserError(f"--seconds must be > 0, got {args.seconds}")
    cfg = load_config(args.config, [*controller_overrides(args), *args.overrides])
    # the latency the loop assumes: the synthetic camera's own, or a webcam's two frames
    cfg = with_assumed_latency(cfg, simulated=args.camera == "synthetic")
    camera = _camera_model(args, cfg)
    out = folder.path
    with contextlib.ExitStack() as stack:
        link, versions = _open_link(args.port, cfg, stack)
        frames, scene, truth = _frame_source(args, cfg, camera, stack)
        if scene is None and getattr(frames, "paced", False):
            # a video file sets the pace: stall detection and the summary follow its rate
            cfg = with_video_rate(cfg, frames.fps, args.camera)
        perception = Perception(camera, cfg, _calibration_covariance(args))
        first, robot = _find_marker(frames, perception, camera.image_size)
        _check_floor_markers(args, cfg, camera, first.image)
        if args.survey is not None:
            import cv2

            survey = cv2.imread(str(args.survey), cv2.IMREAD_COLOR)
            if survey is None:
                raise UserError(f"cannot read the survey image {args.survey}")
            if (survey.shape[1], survey.shape[0]) != tuple(camera.image_size):
                # bad input (exit 2), as detect says it, not "no path found" (exit 3)
                w, h = camera.image_size
                raise UserError(
                    f"--survey {args.survey}: image is {survey.shape[1]}x{survey.shape[0]} "
                    f"but the calibration is for {w}x{h}; not arming"
                )
        elif scene is not None:
            survey = scene.render(None, first.t_s)[0]
        else:
            survey = first.image
        excitation = excitation_from_args(args, cfg.sim.seed)
        if excitation is not None:
            # no path needed: the loop holds P near its start (a line ahead of the robot
            # stands in for the path in the log and the views)
            line = _excite_line(robot.pose)
            path = ReferencePath.from_segments(
                (robot.pose.x_m, robot.pose.y_m), robot.pose.heading_rad, [Line(0.1)]
            )
        else:
            try:
                # the survey shows the robot unless it came from --survey or the renderer
                in_view = args.survey is None and scene is None
                line = perception.find_path(survey, (robot.pose.x_m, robot.pose.y_m), in_view)
            except (PathDetectionError, ValueError) as exc:
                raise UserError(f"no usable path: {exc}; not arming", 3) from None
            path = perception.reference_path(line)
        write_path_csv(out / PATH_CSV, line.points_m)
        seen = VisionLog(out / VISION_CSV)
        stack.callback(seen.close)
        rec = viz.open_recording(
            out / "recording.rrd",
            spawn=args.viewer,
            connect_url=args.connect,
            with_camera=True,
            floor_xy_m=path.points_m,
            # the oldest a pose should get: the assumed latency and a frame period
            pose_age_max_s=(cfg.camera.latency_s or 0.0) + 1 / cfg.rates.camera_hz,
        )
        # the series go to the viewer while the robot runs (every 0.2 s of run time)
        stream = viz.SeriesStream(
            rec,
            d_m=cfg.robot.point_offset_m,
            half_axle_m=cfg.robot.half_axle_m,
            per_frame=True,
            live=bool(args.viewer or args.connect),
        )
        log = TeeLog(RunLogWriter(out / "log.csv"), stream)
        stack.callback(log.close)
        recorder = None
        if args.record is not None:
            recorder = open_recorder(args.record, cfg)
            stack.callback(recorder.close)
            record_setup(recorder, cfg, camera, survey, first.t_s, (robot.pose.x_m, robot.pose.y_m))
            if excitation is not None:
                recorder.write_json("excitation", excitation)
            log = TeeLog(log, RunLogWriter(recorder.log_path))
            stack.callback(log.close)
        true_pose = None if truth is None else (lambda: (truth.latest() or (0, None))[1])
        on_start = None
        if recorder is not None:
            near = (robot.pose.x_m, robot.pose.y_m)

            def on_start(t0: float) -> None:
                record_start(recorder, t0, near)

        def path_problem(frame) -> str:
            return perception.check_path(frame.image, line).problem(cfg.safety.path_moved_m)

        runner = LiveRunner(
            cfg,
            path,
            frames,
            link,
            perception,
            sink=log,
            truth=true_pose,
            on_start=on_start,
            path_check=None if excitation is not None else path_problem,
            excitation=excitation,
        )
        # R is drawn from the loop's own reference (its clock starts when the loop does)
        view = CameraView(
            rec,
            camera,
            cfg,
            line.points_m,
            runner.loop.reference,
            stream,
            line.others_m,
        )

        def on_frame(frame, result, t_cmd: float) -> None:
            seen.add(frame, result)
            if recorder is not None:
                meas = result.measurement
                recorder.write_frame(frame, t_cmd, None if meas is None else meas.pose)
            view(frame, result)

        runner.on_frame = on_frame
        if not args.quiet:
            print(
                f"board v{versions.protocol_version} fw {versions.fw_major}."
                f"{versions.fw_minor}.{versions.fw_patch}; path {line.length_m:.3f} m; "
                "arming",
                file=sys.stderr,
            )
        wall0 = time.monotonic()
        folder.keep_partial = True
        reason = runner.run(args.seconds)
        wall = time.monotonic() - wall0
        health = link.health()
    cols = read_run_log(out / "log.csv")
    st = runner.stats
    true_path = None
    if scene is not None:
        from wmrtrack.app.sim.scenario import load_scenario

        true_path = load_scenario(args.scenario).path
    summary = {
        "mode": "run",
        "camera": args.camera,
        "scenario": args.scenario if scene is not None else None,
        "port": args.port,
        "wall_s": round(wall, 3),
        **control_summary(cols, true_path or path, cfg.reference, cfg.robot.point_offset_m),
        "timing": {
            "frames": st.frames,
            "frames_no_marker": st.frames_no_marker,
            "frame_overruns": st.frame_overruns,
            "max_frame_latency_ms": round(st.max_frame_latency_s * 1e3, 3),
            "telemetry_ticks": st.telemetry_ticks,
            "inner_overruns": st.inner_overruns,
            "max_tick_gap_ms": round(st.max_tick_gap_s * 1e3, 3),
            "frames_dropped_by_camera": getattr(
                frames, "dropped", getattr(frames, "frames_dropped", None)
            ),
            "camera_timestamps": getattr(frames, "timestamp_source", "simulated"),
            "path_checks": len(st.path_check_s),
            "path_check_ms_max": (
                round(max(st.path_check_s) * 1e3, 3) if st.path_check_s else None
            ),
        },
        "latency_ms": latency_summary(st.latency_s),
        "link": {
            "rtt_p50_ms": _ms(health.rtt_p50_s),
            "rtt_p99_ms": _ms(health.rtt_p99_s),
            "telemetry_rate_hz": round(health.telemetry_rate_hz, 2),
            "bad_frames": health.bad_frames,
            "reconnects": health.reconnects,
        },
        "stop_reason": reason,
        "stop_detail": runner.loop.stop_detail or None,
    }
    if recorder is not None:
        summary["recording"] = {"folder": str(args.record), **recorder.stats().__dict__}
    report.write_outputs(
        out,
        summary,
        cols,
        path,
        cfg.robot.point_offset_m,
        half_axle_m=cfg.robot.half_axle_m,
        rec=rec,
        streamed=True,
        latency_s=st.latency_s,
    )
    if not args.quiet:
        print(report.text_summary(summary))
        shown = folder.shown
        print(f"wrote {shown}; open the recording with:  rerun {shown / 'recording.rrd'}")
    if reason in SAFETY_STOPS:
        detail = f" ({runner.loop.stop_detail})" if runner.loop.stop_detail else ""
        print(f"wmrtrack run: safety stop: {reason}{detail}", file=sys.stderr)
        return EXIT_SAFETY_STOP
    return SIGNAL_EXIT.get(reason, 0)


def _ms(v: float | None) -> float | None:
    return None if v is None else round(v * 1e3, 3)
