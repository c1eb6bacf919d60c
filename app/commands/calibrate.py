"""`wmrtrack calibrate`: camera intrinsics, floor extrinsics, and capturing views for them.

  wmrtrack calibrate intrinsics --board chessboard --cols 9 --rows 6 --square 0.025 \\
      --out intrinsics.yaml IMAGES...
  wmrtrack calibrate floor --intrinsics intrinsics.yaml --board charuco --squares-x 8 \\
      --squares-y 6 --square 0.15 --marker 0.11 --dict DICT_4X4_50 --out camera.yaml IMAGE
  wmrtrack calibrate capture --camera 0|video.mp4|synthetic --out DIR [--append] --board ...

  wmrtrack calibrate check --calib camera.yaml [--board charuco ...] IMAGE   (exit 1: moved)

`floor` also records the fixed ArUco markers taped on the floor in its image (the [marker]
dictionary, any id but the robot's and the board's; --floor-markers): `check` then uses
them when they are in its image, so the board need not be laid back, and `run` checks them
in its first frame before it arms.

Exit code 2 for bad input (unreadable images, mixed sizes, board not found, too few usable
views, a file that is not a calibration); nothing is written then.
"""

from __future__ import annotations

import argparse
import datetime
import math
import re
import sys
from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.config import RANGES, Range, ranged
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import check_output_file
from wmrtrack.calibration.boards import (
    BoardDetection,
    BoardError,
    BoardSpec,
    CharucoSpec,
    ChessboardSpec,
    detect_board,
)
from wmrtrack.calibration.calib_file import Calibration, load_calibration, save_calibration
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.check import check_floor_board
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.floor import floor_extrinsics
from wmrtrack.calibration.intrinsics import calibrate_intrinsics, grid_coverage_of
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.calibration.uncertainty import centre_and_worst_corner

MIN_COVERAGE = 7  # of the 3x3 image regions, below which the intrinsics are flagged
VIEW_NAME = re.compile(r"view_(\d+)\.png")  # what `capture` writes: view_000.png, …
# option ranges; two distinct views are the fewest that determine K (zero skew)
MIN_VIEWS_RANGE = Range(2, 1000, "views")
VIEWS_RANGE = Range(1, 1000, "views")
MAX_FRAMES_RANGE = Range(1, 10_000_000, "frames")
# a board of 10^5 squares would be drawn and searched for for minutes
BOARD_COUNT_RANGE = Range(2, 100)
BOARD_SIDE_RANGE = Range(0.0, 10.0, "m", open_lo=True)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="camera intrinsics, floor extrinsics, view capture",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=run)
    sub = p.add_subparsers(dest="step", metavar="STEP", required=True)

    pi = sub.add_parser("intrinsics", help="K and distortion from board images")
    _board_args(pi)
    pi.add_argument("--out", type=Path, required=True, help="calibration file to write")
    pi.add_argument("--rational", action="store_true", help="8-coefficient rational model")
    pi.add_argument(
        "--min-views",
        type=ranged(MIN_VIEWS_RANGE, int),
        default=8,
        help=f"distinct usable views needed, {MIN_VIEWS_RANGE} (default 8)",
    )
    _plot_arg(pi)
    pi.add_argument("images", type=Path, nargs="+", metavar="IMAGES")
    pi.set_defaults(step_func=run_intrinsics)

    pf = sub.add_parser("floor", help="floor extrinsics from a board lying on the floor")
    _board_args(pf)
    pf.add_argument("--intrinsics", type=Path, required=True, help="intrinsics file")
    pf.add_argument("--out", type=Path, required=True, help="calibration file to write")
    _plot_arg(pf)
    pf.add_argument(
        "--placement",
        type=Path,
        action="append",
        default=[],
        metavar="IMAGE",
        help="another image with the board laid elsewhere on the floor (repeatable): the "
        "floor is refined jointly; the floor frame stays the first image's",
    )
    pf.add_argument(
        "--marker-height",
        type=ranged(RANGES["marker.height_m"]),
        default=MarkerSpec().height_m,
        help="height of the robot's marker for the uncertainty report [m] (default "
        f"{MarkerSpec().height_m})",
    )
    pf.add_argument(
        "--floor-markers",
        default="auto",
        metavar="auto|none|ID,ID,...",
        type=_floor_marker_choice,
        help="fixed ArUco markers taped on the floor (the [marker] dictionary, not the robot's "
        "id) to record for `calibrate check` and `run`: auto (default) records every one in "
        "the image, IDs exactly these (each must be in view), none none",
    )
    pf.add_argument("--config", type=Path, help="TOML config ([marker]: dictionary, robot's id)")
    src = pf.add_mutually_exclusive_group(required=True)
    src.add_argument("image", type=Path, nargs="?", help="image of the floor board")
    src.add_argument("--camera", help="grab the frame live from this camera index or device")
    pf.set_defaults(step_func=run_floor)

    pk = sub.add_parser(
        "check",
        help="has the camera moved? the recorded floor markers, or the floor board back in "
        "its place, against the calibration",
        description="The fixed floor markers `calibrate floor` recorded when the file has them "
        "and they are in IMAGE, else the floor board (--board ...). Exit 0: within "
        "calibration.check_tolerance_mm (and its pixel counterpart); 1: the camera moved "
        "beyond it; 2: bad input.",
    )
    pk.add_argument(
        "--board",
        choices=("chessboard", "charuco"),
        help="the floor board (with its sizes): needed unless recorded floor markers are in view",
    )
    _board_args(pk, board_required=False)
    pk.add_argument("--calib", type=Path, required=True, help="calibration file (with floor)")
    pk.add_argument("--config", type=Path, help="TOML config ([calibration] section)")
    pk.add_argument(
        "--tolerance-mm",
        type=ranged(RANGES["calibration.check_tolerance_mm"]),
        help="override calibration.check_tolerance_mm",
    )
    pk.add_argument(
        "image",
        type=Path,
        help="image of the floor markers, or of the floor board in its calibrated place",
    )
    pk.set_defaults(step_func=run_check)

    pc = sub.add_parser(
        "capture",
        help="save frames showing the board in new poses, until the image is covered",
        description="Saves a frame each time the board is in a new pose, prints the 4x4 "
        "coverage grid after each, and stops when at least --views are saved and every cell "
        "of the grid holds corners (or after --max-frames).",
    )
    _board_args(pc)
    pc.add_argument(
        "--camera", required=True, help="device index, video file, or 'synthetic' (renderer)"
    )
    pc.add_argument("--out", type=Path, required=True, help="directory for the views")
    pc.add_argument(
        "--views",
        type=ranged(VIEWS_RANGE, int),
        default=15,
        help=f"views to collect at least, {VIEWS_RANGE} (default 15); capture goes on "
        "until the coverage grid is complete too",
    )
    pc.add_argument("--rrd", type=Path, help="write the views and the coverage to a rerun file")
    pc.add_argument(
        "--viewer", action="store_true", help="show the views and the coverage in a rerun viewer"
    )
    pc.add_argument(
        "--max-frames",
        type=ranged(MAX_FRAMES_RANGE, int),
        default=3000,
        help=f"give up after this many frames, {MAX_FRAMES_RANGE}",
    )
    pc.add_argument(
        "--append",
        action="store_true",
        help="add views to a folder of earlier ones (numbering continues after the last)",
    )
    pc.set_defaults(step_func=run_capture)


def _floor_marker_choice(text: str) -> str | tuple[int, ...]:
    if text in ("auto", "none"):
        return text
    try:
        ids = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected auto, none or marker ids such as 10,11,12, got {text!r}"
        ) from None
    if any(i < 0 for i in ids) or len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"marker ids must be distinct and ≥ 0, got {text!r}")
    return ids


def _plot_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--plot",
        type=Path,
        help="picture of the 1-σ position uncertainty (default: OUT's name + _uncertainty.png)",
    )


def _plot_path(args: argparse.Namespace) -> Path:
    if args.plot is not None:
        return args.plot
    return args.out.with_name(args.out.stem + "_uncertainty.png")


def _board_args(p: argparse.ArgumentParser, board_required: bool = True) -> None:
    if board_required:
        p.add_argument("--board", choices=("chessboard", "charuco"), required=True)
    count, side = ranged(BOARD_COUNT_RANGE, int), ranged(BOARD_SIDE_RANGE)
    p.add_argument(
        "--cols", type=count, help=f"chessboard inner corners per row, {BOARD_COUNT_RANGE}"
    )
    p.add_argument("--rows", type=count, help="chessboard inner corners per column")
    p.add_argument("--squares-x", type=count, help=f"ChArUco squares along x, {BOARD_COUNT_RANGE}")
    p.add_argument("--squares-y", type=count, help="ChArUco squares along y")
    p.add_argument(
        "--square", type=side, required=board_required, help=f"square side, {BOARD_SIDE_RANGE}"
    )
    p.add_argument("--marker", type=side, help="ChArUco marker side [m]")
    p.add_argument("--dict", default="DICT_5X5_100", help="ChArUco dictionary")


def board_from_args(args: argparse.Namespace) -> BoardSpec:
    if args.square is None:
        raise UserError(f"--board {args.board} needs --square (side [m])")
    try:
        if args.board == "chessboard":
            if args.cols is None or args.rows is None:
                raise UserError("--board chessboard needs --cols and --rows (inner corners)")
            return ChessboardSpec(args.cols, args.rows, args.square)
        if args.squares_x is None or args.squares_y is None or args.marker is None:
            raise UserError("--board charuco needs --squares-x, --squares-y and --marker")
        return CharucoSpec(args.squares_x, args.squares_y, args.square, args.marker, args.dict)
    except BoardError as exc:
        raise UserError(f"board: {exc}") from exc


def _read_images(paths: list[Path]) -> tuple[list[np.ndarray], tuple[int, int]]:
    """All images, refusing unreadable ones and mixed sizes before any work is done."""
    images, sizes = [], {}
    for path in paths:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if path.is_file() else None
        if img is None:
            raise UserError(f"{path}: not a readable image")
        images.append(img)
        sizes.setdefault((img.shape[1], img.shape[0]), []).append(path)
    if len(sizes) > 1:
        listing = "; ".join(
            f"{w}x{h}: {len(p)} image(s), e.g. {p[0]}" for (w, h), p in sizes.items()
        )
        raise UserError(f"images of mixed sizes ({listing})")
    return images, next(iter(sizes))


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _save(path: Path, calib: Calibration) -> None:
    try:
        save_calibration(path, calib)
    except (OSError, cv2.error) as exc:
        raise UserError(f"--out {path}: cannot write: {getattr(exc, 'strerror', exc)}") from None


def run_intrinsics(args: argparse.Namespace) -> int:
    board = board_from_args(args)
    inputs = [(p, f"an input view ({p})") for p in args.images]
    check_output_file("--out", args.out, inputs)
    check_output_file("--plot", _plot_path(args), [*inputs, (args.out, "the --out file")])
    images, size = _read_images(args.images)
    detections: list[BoardDetection | None] = [detect_board(img, board) for img in images]
    missing = [str(p) for p, d in zip(args.images, detections, strict=True) if d is None]
    if missing:
        print(f"board not found in {len(missing)} image(s): {', '.join(missing)}")
    try:
        result = calibrate_intrinsics(
            detections, size, rational=args.rational, min_views=args.min_views
        )
    except CalibrationError as exc:
        # name the option: the user can add views, or knowingly accept fewer
        raise UserError(f"{exc} (--min-views {args.min_views}; board: {board.name})") from exc
    for i in result.duplicate_views:
        print(f"  {args.images[i]}: repeats an earlier view, not used")
    for i, err in result.per_view_rms_px.items():
        print(f"  {args.images[i]}: {err:.3f} px")
    for i in result.rejected_views:
        print(f"  {args.images[i]}: rejected as an outlier")
    k = result.camera_matrix
    print(
        f"RMS {result.rms_px:.3f} px over {len(result.per_view_rms_px)} views; "
        f"fx {k[0, 0]:.1f} fy {k[1, 1]:.1f} cx {k[0, 2]:.1f} cy {k[1, 2]:.1f} px"
    )
    missing_regions = result.coverage.missing
    if 9 - len(missing_regions) < MIN_COVERAGE:
        print(
            "warning: the views cover the image poorly; no board corners in the "
            f"{', '.join(missing_regions)} region(s): add views there",
            file=sys.stderr,
        )
    grid = result.grid
    print("coverage (4x4 grid, # corners seen):")
    print("  " + grid.text().replace("\n", "\n  "))
    if grid.empty_cells:
        print(f"coverage: {grid.describe()}")
    cam = CameraModel(k, result.dist_coeffs, size, np.zeros(3), np.zeros(3))
    centre, corner = centre_and_worst_corner(cam, result.covariance, None)
    print(
        f"1-sigma of a ray at 1 m: {centre * 1e3:.2f} mm at the image centre, "
        f"{corner * 1e3:.2f} mm at the worst corner (the floor step adds its share)"
    )
    _plot(
        _plot_path(args),
        images[0],
        cam,
        result.covariance,
        result.corners_px,
        None,
        "1-sigma [mm] of a ray at 1 m; dots: corners seen",
    )
    _save(
        args.out,
        Calibration(
            camera_matrix=k,
            dist_coeffs=result.dist_coeffs,
            image_size=size,
            rms_px=result.rms_px,
            board=board.name,
            n_views=len(result.per_view_rms_px),
            calibration_time=_now(),
            std_deviations_intrinsics=result.std_deviations_intrinsics,
            intrinsics_covariance=result.covariance,
            calibration_corners_px=result.corners_px,
        ),
    )
    print(f"wrote {args.out}")
    return 0


def _plot(path: Path, background, cam, covariance, corners, height_m, title) -> None:
    from wmrtrack.app.uncertainty_plot import uncertainty_image, write_uncertainty_png

    write_uncertainty_png(
        path, uncertainty_image(background, cam, covariance, corners, height_m, title)
    )
    print(f"wrote {path}")


def _grab_live(device: str) -> np.ndarray:
    from wmrtrack.drivers.camera import CameraError, CameraSettings, LiveCamera

    try:
        with LiveCamera(CameraSettings(device=device)) as cam:
            for _ in range(10):  # let auto exposure settle
                frame = cam.read(timeout_s=3.0)
    except CameraError as exc:
        raise UserError(str(exc), exit_code=4) from exc
    if frame is None:
        raise UserError(f"camera {device}: no frame", exit_code=4)
    return cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)


def run_floor(args: argparse.Namespace) -> int:
    board = board_from_args(args)
    inputs = [
        (args.intrinsics, "the --intrinsics file"),
        (args.image, "the input image"),
        (args.config, "the --config file"),
    ]
    check_output_file("--out", args.out, inputs)
    check_output_file("--plot", _plot_path(args), [*inputs, (args.out, "the --out file")])
    try:
        intr = load_calibration(args.intrinsics)
    except CalibrationError as exc:
        raise UserError(str(exc)) from exc
    if args.camera is not None:
        image = _grab_live(args.camera)
        name = f"camera {args.camera}"
    else:
        (image,), _ = _read_images([args.image])
        name = str(args.image)
    size = (image.shape[1], image.shape[0])
    if size != intr.image_size:
        raise UserError(
            f"{name} is {size[0]}x{size[1]} but {args.intrinsics} was calibrated at "
            f"{intr.image_size[0]}x{intr.image_size[1]} (image_width/image_height)"
        )
    detection = detect_board(image, board)
    if detection is None:
        raise UserError(f"{name}: board not found ({board.name})")
    try:
        result = floor_extrinsics(intr.intrinsics_model(), detection, intr.intrinsics_covariance)
    except CalibrationError as exc:
        raise UserError(f"{name}: {exc}") from exc
    if args.placement:
        result = _joint_floor(args, board, intr, detection, result)
    cam = result.camera
    print(
        f"floor board: {len(detection.ids)} corners, reprojection RMS {result.rms_px:.3f} px; "
        f"camera {result.camera_height_m:.3f} m above the floor"
    )
    floor_markers = _record_floor_markers(args, board, cam, image, name)
    if result.covariance is not None:
        for label, height in (
            ("floor", 0.0),
            (f"marker height {args.marker_height:g} m", args.marker_height),
        ):
            centre, corner = centre_and_worst_corner(cam, result.covariance, height)
            print(
                f"1-sigma position on the {label}: {centre * 1e3:.2f} mm at the image centre, "
                f"{corner * 1e3:.2f} mm at the worst corner"
            )
        _plot(
            _plot_path(args),
            image,
            cam,
            result.covariance,
            np.vstack(
                [
                    c
                    for c in (intr.calibration_corners_px, detection.image_points_px)
                    if c is not None
                ]
            ),
            0.0,
            "1-sigma [mm] of a floor position; dots: corners seen",
        )
    else:
        print(
            f"no uncertainty: {args.intrinsics} has no intrinsics_covariance "
            "(calibrate the intrinsics again to get one)"
        )
    _save(
        args.out,
        Calibration(
            camera_matrix=intr.camera_matrix,
            dist_coeffs=intr.dist_coeffs,
            image_size=intr.image_size,
            rvec=cam.rvec,
            tvec=cam.tvec,
            rms_px=intr.rms_px,
            floor_rms_px=result.rms_px,
            board=f"{intr.board}; floor: {board.name}",
            n_views=intr.n_views,
            calibration_time=_now(),
            std_deviations_intrinsics=intr.std_deviations_intrinsics,
            intrinsics_covariance=intr.intrinsics_covariance,
            calibration_covariance=result.covariance,
            calibration_corners_px=intr.calibration_corners_px,
            floor_corners_px=detection.image_points_px,
            floor_markers=floor_markers,
        ),
    )
    print(f"wrote {args.out}")
    return 0


def _record_floor_markers(args, board: BoardSpec, camera: CameraModel, image, name: str):
    """The fixed floor markers in the floor image, measured through the new calibration
    (None: none asked for or seen). Not the robot's marker, nor the board's own markers
    when the board's dictionary is the markers'."""
    from wmrtrack.app.config import load_config
    from wmrtrack.calibration.floor_markers import measure_floor_markers
    from wmrtrack.vision.floor_markers import find_floor_markers

    if args.floor_markers == "none":
        return None
    spec = load_config(args.config).marker
    exclude = {spec.marker_id}
    if isinstance(board, CharucoSpec) and board.dictionary == spec.dictionary:
        exclude |= {i for i, _ in board.markers()}
    wanted = None if args.floor_markers == "auto" else args.floor_markers
    if wanted is not None:
        clash = sorted(exclude & set(wanted))
        if clash:
            whose = "the robot's" if clash[0] == spec.marker_id else "one of the board's"
            raise UserError(f"--floor-markers: id {clash[0]} is {whose} marker id")
    seen = find_floor_markers(image, camera, spec.dictionary, wanted, exclude)
    if seen.duplicate_ids:
        raise UserError(
            f"{name}: floor marker id {seen.duplicate_ids[0]} is in view twice; "
            "give each fixed marker its own id"
        )
    if wanted is not None:
        missing = [i for i in wanted if i not in seen.corners_px]
        if missing:
            raise UserError(
                f"{name}: floor marker(s) {', '.join(map(str, missing))} not found "
                f"({spec.dictionary}, --floor-markers)"
            )
    markers = measure_floor_markers(camera, spec.dictionary, seen.corners_px)
    if markers is None:
        print(
            f"no fixed floor markers in view ({spec.dictionary}, ids other than the robot's "
            f"{spec.marker_id}): `calibrate check` will need the board laid back here"
        )
        return None
    print(
        f"floor markers recorded: {', '.join(map(str, markers.ids))} ({spec.dictionary}); "
        "`calibrate check` and `run` check the camera against them"
    )
    return markers


EXIT_MOVED = 1


def run_check(args: argparse.Namespace) -> int:
    from wmrtrack.app.camera_check import check_against_floor_markers, check_figures, marker_ids
    from wmrtrack.app.config import load_config

    board = board_from_args(args) if args.board is not None else None
    tolerance = args.tolerance_mm
    if tolerance is None:
        tolerance = load_config(args.config).calibration.check_tolerance_mm
    try:
        calib = load_calibration(args.calib)
        camera = calib.camera_model()
    except CalibrationError as exc:
        raise UserError(str(exc)) from exc
    (image,), size = _read_images([args.image])
    if size != camera.image_size:
        raise UserError(
            f"{args.image} is {size[0]}x{size[1]} but {args.calib} was calibrated at "
            f"{camera.image_size[0]}x{camera.image_size[1]} (image_width/image_height)"
        )
    r = None
    if calib.floor_markers is not None:
        r = check_against_floor_markers(camera, calib.floor_markers, image, tolerance)
        if r is None and board is not None:
            print(
                f"none of the floor markers {marker_ids(calib.floor_markers.ids)} recorded in "
                f"{args.calib} is in {args.image}; checking the floor board instead"
            )
    if r is None:
        if board is None:
            raise UserError(
                f"{args.image}: nothing to check against: "
                + (
                    "no recorded floor marker in view"
                    if calib.floor_markers is not None
                    else f"{args.calib} records no floor markers"
                )
                + " and no --board given"
            )
        detection = detect_board(image, board)
        if detection is None:
            raise UserError(f"{args.image}: board not found ({board.name})")
        r = check_floor_board(camera, detection, tolerance)
        what = f"floor board, {r.n_corners} corners"
        whose = "the board is not where `calibrate floor` saw it"
    else:
        ids = [i for i, _ in r.per_marker_mm]
        what = f"floor markers {marker_ids(ids)}, {r.n_corners} corners"
        whose = "a floor marker was moved"
    print(f"{what}: {check_figures(r)}")
    if r.moved:
        for i, mm in r.per_marker_mm:
            print(f"  marker {i}: {mm:.2f} mm from where it was recorded")
        print(
            f"the camera has moved since it was calibrated (or {whose}): "
            "run `wmrtrack calibrate floor` again"
        )
        return EXIT_MOVED
    print("calibration holds")
    return 0


def _joint_floor(args, board, intr, detection, single):
    from wmrtrack.calibration.floor import refine_floor_jointly

    images, size = _read_images(args.placement)
    if size != intr.image_size:
        raise UserError(f"--placement images are {size[0]}x{size[1]}, not the calibration's")
    dets = [detection]
    for path, img in zip(args.placement, images, strict=True):
        det = detect_board(img, board)
        if det is None:
            raise UserError(f"{path}: board not found ({board.name})")
        dets.append(det)
    try:
        joint, placements = refine_floor_jointly(
            intr.intrinsics_model(), dets, intr.intrinsics_covariance
        )
    except CalibrationError as exc:
        raise UserError(f"--placement: {exc}") from exc
    moved = 1e3 * np.linalg.norm(joint.camera.camera_centre_m - single.camera.camera_centre_m)
    for path, (x, y, yaw) in zip(args.placement, placements, strict=True):
        print(f"  {path}: board at x {x:.3f} m, y {y:.3f} m, turned {math.degrees(yaw):.1f} deg")
    print(
        f"joint floor from {len(dets)} placements: reprojection RMS {joint.rms_px:.3f} px; "
        f"camera centre moved {moved:.1f} mm from the first placement's alone"
    )
    return joint


def synthetic_capture_camera():
    """The camera `capture --camera synthetic` renders through (2.2 m up, tilted 17°)."""
    from wmrtrack.calibration.camera import CameraModel

    return CameraModel.looking_at(
        (0.0, -1.0, 2.2), tilt_rad=0.3, dist_coeffs=(-0.2, 0.05, 0.0, 0.0, 0.0)
    )


class _SyntheticBoardSource:
    """The renderer moving a board through calibration poses, as a frame source."""

    def __init__(self, board: BoardSpec, n_poses: int) -> None:
        from wmrtrack.drivers.sim.synthetic_boards import calibration_poses
        from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

        cam = synthetic_capture_camera()
        self._scene = SyntheticScene(cam, None, seed=0)
        self._board = board
        self._poses = calibration_poses(cam, board, n_poses, seed=0, fill=0.45)
        self._i = 0

    def read(self):
        if self._i >= len(self._poses):
            return None
        image, _ = self._scene.render_board(self._board, self._poses[self._i])
        self._i += 1
        return image

    def close(self) -> None:
        pass


def _open_capture_source(camera: str, board: BoardSpec, n_views: int):
    """A callable returning the next BGR frame or None, and a closer."""
    if camera == "synthetic":
        # more poses than views: some are refused as repeats, and the grid may need more
        src = _SyntheticBoardSource(board, 2 * n_views + 5)
        return src.read, src.close
    from wmrtrack.drivers.camera import CameraError, CameraSettings, LiveCamera
    from wmrtrack.drivers.video_file import VideoFileSource

    try:
        if Path(camera).is_file():
            video = VideoFileSource(camera)
        else:
            video = LiveCamera(CameraSettings(device=camera))
    except CameraError as exc:
        raise UserError(str(exc), exit_code=4 if not Path(camera).suffix else 2) from exc

    def read():
        frame = video.read()
        return None if frame is None else frame.image

    return read, video.close


def _is_new_pose(det: BoardDetection, saved: list[BoardDetection], diag_px: float) -> bool:
    """A view is new if the board's centre moved or its apparent shape changed enough."""
    centre = det.image_points_px.mean(axis=0)
    spread = det.image_points_px.std(axis=0)
    for other in saved:
        moved = np.linalg.norm(centre - other.image_points_px.mean(axis=0)) / diag_px
        reshaped = np.abs(np.log(spread / np.maximum(other.image_points_px.std(axis=0), 1e-6)))
        if moved < 0.08 and (reshaped < 0.15).all():
            return False
    return True


def _earlier_views(out: Path, append: bool) -> list[tuple[int, Path]]:
    """The views (number, path) already in ``out``; a folder holding some is refused
    without ``--append``, so that a second capture never writes over the first."""
    if not out.exists():
        return []
    if not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    views = sorted((int(m[1]), p) for p in out.iterdir() if (m := VIEW_NAME.fullmatch(p.name)))
    if views and not append:
        raise UserError(
            f"--out {out} holds {len(views)} earlier view(s); add --append to add to them, "
            "or pick a new folder"
        )
    return views


def _detections_in(paths: list[Path], board: BoardSpec) -> list[BoardDetection]:
    """The board in earlier views, so that --append skips poses the folder already has."""
    found = []
    for path in paths:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        det = None if image is None else detect_board(image, board)
        if det is not None:
            found.append(det)
    return found


def run_capture(args: argparse.Namespace) -> int:
    board = board_from_args(args)
    earlier = _earlier_views(args.out, args.append)
    first = earlier[-1][0] + 1 if earlier else 0  # numbering continues after the highest
    if args.rrd is not None:
        check_output_file("--rrd", args.rrd, [])
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {args.out}: cannot create the folder: {exc.strerror}") from None
    read, close = _open_capture_source(args.camera, board, args.views)
    known = _detections_in([p for _, p in earlier], board)
    saved: list[BoardDetection] = []
    size = None
    grid = None
    view = None
    if args.rrd is not None or args.viewer:
        from wmrtrack.app.capture_view import CaptureView

        view = CaptureView(args.rrd, spawn=args.viewer)
    try:
        for _ in range(args.max_frames):
            image = read()
            if image is None:
                break
            size = (image.shape[1], image.shape[0])
            det = detect_board(image, board)
            if det is None or not _is_new_pose(det, known + saved, math.hypot(*size)):
                continue
            path = args.out / f"view_{first + len(saved):03d}.png"
            if path.exists() or not cv2.imwrite(str(path), image):
                raise UserError(f"{path}: could not be written")
            saved.append(det)
            # the same 4x4 grid `calibrate intrinsics` reports, over every view in the folder
            grid = grid_coverage_of([d.image_points_px for d in known + saved], size)
            print(f"saved {path} ({len(saved)}/{args.views}); coverage:")
            print("  " + grid.text().replace("\n", "\n  "))
            if grid.empty_cells:
                print(f"  {grid.describe()}")
            if view is not None:
                view.log(first + len(saved) - 1, image, det.image_points_px, grid)
            if len(saved) >= args.views and not grid.empty_cells:
                print(f"coverage complete with {len(known) + len(saved)} views")
                break
    finally:
        close()
        if view is not None:
            view.close()
    if len(saved) < args.views:
        print(f"only {len(saved)} of {args.views} views collected", file=sys.stderr)
        return 3 if not saved else 0
    if grid is not None and grid.empty_cells:
        print(f"coverage incomplete: {grid.describe()}", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the chosen step (intrinsics, floor or capture)."""
    return args.step_func(args)
