"""`wmrtrack detect`: the robot's pose and the taped path in one image, as JSON.

Exit codes: 0 marker (and path, unless --no-path) found; 2 bad input (unreadable image or
calibration, size mismatch, bad option); 3 no marker or no path (the JSON is still printed,
with ``"robot": null`` or ``"path": null`` and ``"path_error"``, and --overlay draws the
pieces of tape that were seen, in the viewer's colour for them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app import palette
from wmrtrack.app.config import RANGES, Range, ranged
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import check_output_file, replaced_file
from wmrtrack.calibration.calib_file import load_calibration
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.marker_spec import MarkerError, MarkerSpec
from wmrtrack.vision.marker import MarkerDetection, MarkerDetector
from wmrtrack.vision.path_line import (
    PathDetectionError,
    PathLine,
    PathSettings,
    TapeSpec,
    detect_path,
    robot_exclusion_px,
)
from wmrtrack.vision.pose_uncertainty import PoseUncertainty, pose_uncertainty
from wmrtrack.vision.tape_mask import describe

EXIT_NO_MARKER = 3  # no marker, or no path: what the image does not show
ROBOT_RADIUS_M = 0.17  # [m] the body hidden from the tape search around the marker


ROBOT_RADIUS_RANGE = Range(0.0, 1.0, "m")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "detect",
        help="robot pose and taped path in one image, as JSON",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("image", type=Path, help="the camera image (any format OpenCV reads)")
    p.add_argument("--calib", type=Path, required=True, help="calibration file (with floor)")
    p.add_argument("--config", type=Path, help="TOML config ([marker], [tape] sections)")
    p.add_argument("--marker-dict", help="ArUco dictionary (default DICT_4X4_50)")
    p.add_argument(
        "--marker-id", type=ranged(RANGES["marker.marker_id"], int), help="marker id (default 0)"
    )
    p.add_argument(
        "--marker-size",
        type=ranged(RANGES["marker.size_m"]),
        help=f"marker side, {RANGES['marker.size_m']} (default 0.08)",
    )
    p.add_argument(
        "--marker-height",
        type=ranged(RANGES["marker.height_m"]),
        help=f"marker height, {RANGES['marker.height_m']} (default 0.15)",
    )
    p.add_argument(
        "--robot-radius",
        type=ranged(ROBOT_RADIUS_RANGE),
        default=ROBOT_RADIUS_M,
        help=f"radius hidden from the tape search around the robot [m] (default {ROBOT_RADIUS_M})",
    )
    p.add_argument(
        "--start",
        type=_xy,
        metavar="X,Y",
        help="where the robot stands [m], when its marker is hidden: its body is kept out of "
        "the tape search there and the path starts nearest it",
    )
    p.add_argument("--no-path", action="store_true", help="skip the path detection")
    p.add_argument("--overlay", type=Path, help="write the image with both drawn on it")
    p.set_defaults(func=run)


def _xy(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y in metres, got {text!r}")
    return x, y


def _settings(args: argparse.Namespace) -> tuple[MarkerSpec, TapeSpec, PathSettings]:
    marker, tape, path = MarkerSpec(), TapeSpec(), PathSettings()
    if args.config is not None:
        from wmrtrack.app.config import load_config

        cfg = load_config(args.config)
        marker, tape, path = cfg.marker, cfg.tape, cfg.path_detection
    overrides = {
        "dictionary": args.marker_dict,
        "marker_id": args.marker_id,
        "size_m": args.marker_size,
        "height_m": args.marker_height,
    }
    try:
        marker = dataclasses.replace(
            marker, **{k: v for k, v in overrides.items() if v is not None}
        )
    except MarkerError as exc:
        raise UserError(str(exc)) from exc
    return marker, tape, path


def _robot_json(det: MarkerDetection | None, unc: PoseUncertainty | None = None) -> dict | None:
    if det is None:
        return None
    extra = {}
    if unc is not None:
        extra = {
            "position_sigma_mm": round(unc.position_sigma_mm, 4),
            "heading_sigma_deg": round(unc.heading_sigma_deg, 5),
            "position_covariance_m2": [[float(v) for v in r] for r in unc.position_covariance_m2],
        }
    return {
        "x_m": det.pose.x_m,
        "y_m": det.pose.y_m,
        "heading_rad": det.pose.heading_rad,
        "flags": sorted(det.flags),
        "residual_m": det.quality.residual_m,
        "size_px": det.quality.size_px,
        **extra,
    }


def _marker_json(det: MarkerDetection | None) -> dict | None:
    if det is None:
        return None
    return {
        "id": det.marker_id,
        "x_m": det.centre_m[0],
        "y_m": det.centre_m[1],
        "corners_px": np.round(det.corners_px, 3).tolist(),
    }


def _pieces_json(pieces: tuple[np.ndarray, ...]) -> list[dict]:
    out = []
    for p in pieces:
        mid = p[len(p) // 2]
        length = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
        out.append({"length_m": round(length, 4), "middle_m": [round(float(v), 4) for v in mid]})
    return out


OTHERS_BGR = palette.PATH_OTHERS[::-1]  # tape seen but not the path: as in the viewer


def _draw_overlay(
    image: np.ndarray,
    camera,
    det: MarkerDetection | None,
    line: PathLine | None,
    others: tuple[np.ndarray, ...] = (),
):
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    for piece in others:
        px = camera.project(np.column_stack([piece, np.zeros(len(piece))]))
        px = px[np.all(np.isfinite(px), axis=1)]
        cv2.polylines(
            out, [np.round(px * 4).astype(np.int32)], False, OTHERS_BGR, 2, cv2.LINE_AA, 2
        )
    if line is not None:
        px = camera.project(np.column_stack([line.points_m, np.zeros(len(line.points_m))]))
        px = px[np.all(np.isfinite(px), axis=1)]
        cv2.polylines(
            out, [np.round(px * 4).astype(np.int32)], False, (0, 200, 0), 1, cv2.LINE_AA, 2
        )
        if len(px):
            cv2.circle(out, tuple(np.round(px[0]).astype(int)), 5, (0, 200, 0), 2)
    if det is not None:
        cv2.polylines(
            out,
            [np.round(det.corners_px * 4).astype(np.int32)],
            True,
            (0, 0, 255),
            1,
            cv2.LINE_AA,
            2,
        )
        p0 = np.array([[det.pose.x_m, det.pose.y_m, 0.0]])
        tip = p0 + 0.1 * np.array([[np.cos(det.pose.heading_rad), np.sin(det.pose.heading_rad), 0]])
        a, b = camera.project(np.vstack([p0, tip]))
        if np.all(np.isfinite([a, b])):
            cv2.arrowedLine(
                out, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), (0, 0, 255), 2
            )
    return out


def _check_overlay(args: argparse.Namespace) -> None:
    """Before any work: the overlay is writable, has an image extension, and is no input."""
    inputs = [
        (args.image, "the input image"),
        (args.calib, "the --calib file"),
        (args.config, "the --config file"),
    ]
    check_output_file("--overlay", args.overlay, inputs)
    if not cv2.haveImageWriter(str(args.overlay)):
        raise UserError(f"--overlay {args.overlay}: not an image file name (.png, .jpg, …)")


def run(args: argparse.Namespace) -> int:
    if args.overlay is not None:
        _check_overlay(args)
    marker_spec, tape, path_settings = _settings(args)
    try:
        calib = load_calibration(args.calib)
        camera = calib.camera_model()
    except CalibrationError as exc:
        raise UserError(f"calibration: {exc}") from exc
    # a FIFO or a folder would block or confuse imread: only a regular file is an image
    image = cv2.imread(str(args.image), cv2.IMREAD_COLOR) if args.image.is_file() else None
    if image is None:
        raise UserError(f"{args.image}: cannot read the image (missing or not an image)")
    h, w = image.shape[:2]
    if (w, h) != tuple(camera.image_size):
        cw, ch = camera.image_size
        raise UserError(f"{args.image}: image is {w}x{h} but the calibration is for {cw}x{ch}")
    det = MarkerDetector(camera, marker_spec).detect(image, t_s=0.0)
    unc = None if det is None else pose_uncertainty(det, marker_spec, camera, calib.covariance)
    line = None
    path_error = None
    others: tuple[np.ndarray, ...] = ()
    if not args.no_path:
        exclude = []
        start = args.start
        if det is not None:
            start = (det.pose.x_m, det.pose.y_m)
        if start is not None:
            exclude = [robot_exclusion_px(camera, start, args.robot_radius, marker_spec.height_m)]
        try:
            line = detect_path(image, camera, tape, path_settings, start, exclude)
            others = line.others_m
        except PathDetectionError as exc:
            path_error = str(exc)
            others = exc.pieces_m
    result = {
        "robot": _robot_json(det, unc),
        "marker": _marker_json(det),
        "path": None if line is None else np.round(line.points_m, 6).tolist(),
    }
    if line is not None:
        result["path_length_m"] = line.length_m
        result["path_gaps_m"] = [list(g) for g in line.gaps_m]
        result["tape"] = describe(line.tape) if line.tape is not None else None
        result["path_others"] = _pieces_json(others)
    if path_error is not None:
        result["path_error"] = path_error
        result["pieces_seen"] = _pieces_json(others)
    print(json.dumps(result))
    if args.overlay is not None:
        overlay = _draw_overlay(image, camera, det, line, others)
        try:
            with replaced_file(args.overlay) as tmp:
                if not cv2.imwrite(str(tmp), overlay):
                    raise OSError("cannot encode the image")
        except (cv2.error, OSError):
            raise UserError(f"{args.overlay}: cannot write the overlay image") from None
    code = 0
    if line is not None and tape.polarity == "auto":
        print(f"wmrtrack detect: tape looks {describe(line.tape)} (auto)", file=sys.stderr)
    if line is not None and others:
        print(f"wmrtrack detect: {len(others)} other piece(s) of tape ignored", file=sys.stderr)
    if path_error is not None:
        print(f"wmrtrack detect: no path: {path_error}", file=sys.stderr)
        code = EXIT_NO_MARKER
    if det is None:
        hint = "" if args.start is not None else " (--start X,Y says where the robot is)"
        print(
            f"wmrtrack detect: no marker {marker_spec.dictionary} id {marker_spec.marker_id} "
            f"found{hint}",
            file=sys.stderr,
        )
        code = EXIT_NO_MARKER
    return code
