"""Marker pose and path centreline against the synthetic renderer's exact ground truth.

Setups span the issue's range (camera 1.5–3 m, tilt 0–30°, real distortion, poses over the
whole view to within 30 px of the border); the bounds of issue 4 are asserted on clean and
mild images, medium and hard are printed (benchmarks/bench_vision.py prints the full
table). Lenses: the focal length grows with the height so the floor seen stays ~2–3 m wide,
as one would choose it; the marker is then 25–60 px wide.
"""

from __future__ import annotations

import math
import re

import cv2
import numpy as np
import pytest

from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import Pose, wrap_angle
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene
from wmrtrack.drivers.sim.synthetic_setups import (
    LEVELS,
    SETUPS,
    arc_ends_path,
    make_camera,
    poses_over_view,
    view_path,
)
from wmrtrack.vision.marker import MarkerDetector
from wmrtrack.vision.path_line import PathDetectionError, detect_path, robot_exclusion_px
from wmrtrack.vision.skeleton import crossing_numbers, order_branches, thin

ROBOT_RADIUS_M = 0.17  # circumscribes the renderer's 0.24 × 0.20 m body, with margin


def marker_errors(setup: str, level: str, n: int, seed: int = 0):
    camera = make_camera(setup)
    scene = SyntheticScene(camera, None, marker=MarkerSpec(), degradation=LEVELS[level], seed=seed)
    detector = MarkerDetector(camera, MarkerSpec())
    pos, head, missed, visible = [], [], 0, 0
    for i, pose in enumerate(poses_over_view(camera, n, seed)):
        image, truth = scene.render(pose, t_s=i / 30.0)
        if not truth.marker_visible:
            continue
        visible += 1
        det = detector.detect(image, t_s=i / 30.0)
        if det is None:
            missed += 1
            continue
        pos.append(math.hypot(det.pose.x_m - pose.x_m, det.pose.y_m - pose.y_m))
        head.append(abs(wrap_angle(det.pose.heading_rad - pose.heading_rad)))
    return np.array(pos), np.degrees(np.array(head)), missed, visible


@pytest.mark.parametrize("setup", list(SETUPS))
@pytest.mark.parametrize("level", ["clean", "mild"])
def test_marker_pose_accuracy(setup: str, level: str) -> None:
    pos, head, missed, visible = marker_errors(setup, level, n=9)
    assert visible >= 6
    assert missed == 0
    assert pos.mean() <= 0.5e-3 and pos.max() <= 2e-3, pos
    assert head.mean() <= 0.3 and head.max() <= 1.0, head


@pytest.mark.parametrize("setup", list(SETUPS))
@pytest.mark.parametrize("level", ["medium", "hard"])
def test_marker_pose_degraded_reported(setup: str, level: str, capsys) -> None:
    pos, head, missed, visible = marker_errors(setup, level, n=6, seed=1)
    with capsys.disabled():
        print(
            f"\n[marker {setup} {level}] detected {visible - missed}/{visible}, "
            f"pos mean {1e3 * pos.mean():.3f} max {1e3 * pos.max():.3f} mm, "
            f"heading mean {head.mean():.3f} max {head.max():.3f} deg"
        )
    if level == "medium":
        assert missed == 0  # issue: detected in every clean/mild/medium frame
    assert len(pos) > 0


@pytest.mark.parametrize("setup", list(SETUPS))
def test_no_detection_without_marker(setup: str) -> None:
    camera = make_camera(setup)
    scene = SyntheticScene(camera, view_path(camera).points_m, degradation=LEVELS["mild"])
    image, _ = scene.render(None)
    assert MarkerDetector(camera).detect(image, t_s=0.0) is None


def path_errors(setup: str, level: str, robot_s_frac: float | None):
    camera = make_camera(setup)
    path = view_path(camera)
    scene = SyntheticScene(camera, path.points_m, degradation=LEVELS[level], seed=3)
    exclude, start = [], None
    pose = None
    if robot_s_frac is not None:
        p = path.at(robot_s_frac * path.length_m)
        pose = Pose(p.x_m, p.y_m, p.heading_rad)
    image, _ = scene.render(pose)
    if pose is not None:
        det = MarkerDetector(camera).detect(image, t_s=0.0)
        assert det is not None
        exclude = [robot_exclusion_px(camera, det.centre_m, ROBOT_RADIUS_M, 0.15)]
        start = (det.pose.x_m, det.pose.y_m)
    line = detect_path(image, camera, start_near_xy_m=start, exclude_px=exclude)
    dist = path.distance_to(line.points_m[:, 0], line.points_m[:, 1])
    return path, line, dist


@pytest.mark.parametrize("setup", list(SETUPS))
@pytest.mark.parametrize("level", ["clean", "mild"])
def test_path_centreline_with_robot_on_tape(setup: str, level: str, capsys) -> None:
    path, line, dist = path_errors(setup, level, robot_s_frac=0.45)
    s = np.arange(len(dist)) * 0.005
    bridged = np.zeros(len(dist), dtype=bool)
    for a, b in line.gaps_m:
        bridged |= (s >= a) & (s <= b)
    seen = dist[~bridged]
    with capsys.disabled():
        print(
            f"\n[path {setup} {level}] seen: mean {1e3 * seen.mean():.2f} max "
            f"{1e3 * seen.max():.2f} mm; bridged under the robot: max "
            f"{1e3 * dist[bridged].max():.2f} mm over {bridged.sum() * 5} mm"
        )
    # the bounds hold where the tape is seen; under the robot it is interpolated
    assert seen.mean() <= 1e-3 and seen.max() <= 3e-3, (seen.mean(), seen.max())
    assert abs(line.length_m / path.length_m - 1.0) <= 0.01
    assert len(line.gaps_m) == 1  # the stretch under the robot, bridged
    steps = np.linalg.norm(np.diff(line.points_m, axis=0), axis=1)
    assert np.allclose(steps, 0.005, atol=0.0005)


@pytest.mark.parametrize("setup", list(SETUPS))
def test_path_starts_at_the_end_nearest_the_robot(setup: str) -> None:
    # the robot near the far end hides it; the line must still run from there to s = 0
    path, line, _ = path_errors(setup, "clean", robot_s_frac=0.9)
    robot = path.at(0.9 * path.length_m)
    first, last = line.points_m[0], line.points_m[-1]
    assert math.hypot(*(first - (robot.x_m, robot.y_m))) < math.hypot(
        *(last - (robot.x_m, robot.y_m))
    )
    start = path.at(0.0)
    assert math.hypot(last[0] - start.x_m, last[1] - start.y_m) < 0.005


@pytest.mark.parametrize("setup", list(SETUPS))
@pytest.mark.parametrize("level", ["clean", "mild"])
@pytest.mark.parametrize("shape", ["lines-at-ends", "arcs-at-ends"])
def test_path_ends_where_the_tape_ends(setup: str, level: str, shape: str) -> None:
    # a survey frame (no robot): both square-cut ends must be found, not a texture blotch
    # past them nor the half width that thinning eats. Measured: ≤ 0.5 mm along the path,
    # ≤ 1.7 mm across it (the end's last few mm of centreline are extrapolated)
    camera = make_camera(setup)
    path = view_path(camera) if shape == "lines-at-ends" else arc_ends_path(camera)
    scene = SyntheticScene(camera, path.points_m, degradation=LEVELS[level], seed=5)
    image, _ = scene.render(None)
    start = path.at(0.0)
    line = detect_path(image, camera, start_near_xy_m=(start.x_m, start.y_m))
    for got, s_m in ((line.points_m[0], 0.0), (line.points_m[-1], path.length_m)):
        ref = path.at(s_m)
        err = got - (ref.x_m, ref.y_m)
        along = float(err @ (math.cos(ref.heading_rad), math.sin(ref.heading_rad)))
        across = float(err @ (-math.sin(ref.heading_rad), math.cos(ref.heading_rad)))
        assert abs(along) <= 1e-3 and abs(across) <= 2e-3, (s_m, along, across)


@pytest.mark.parametrize("level", ["medium", "hard"])
def test_path_degraded_reported(level: str, capsys) -> None:
    path, line, dist = path_errors("2.2m-15deg", level, robot_s_frac=0.45)
    with capsys.disabled():
        print(
            f"\n[path 2.2m-15deg {level}] mean {1e3 * dist.mean():.2f} max "
            f"{1e3 * dist.max():.2f} mm, length {100 * (line.length_m / path.length_m - 1):+.2f} %"
        )
    assert dist.mean() < 5e-3


def _tape_image(strokes) -> np.ndarray:
    """A light floor with dark tape strokes drawn ~ one tape width (10 px) wide."""
    image = np.full((720, 1280, 3), 200, np.uint8)
    for stroke in strokes:
        stroke(image)
    return image


def _line(a, b):
    return lambda im: cv2.line(im, a, b, (60, 60, 60), 10)


def _y_stroke(im: np.ndarray) -> None:
    for a, b in (((300, 360), (640, 360)), ((640, 360), (940, 200)), ((640, 360), (940, 520))):
        cv2.line(im, a, b, (60, 60, 60), 10)


@pytest.mark.parametrize(
    ("strokes", "message", "where_px"),
    [
        ([_y_stroke], "branches", (640, 360)),
        ([lambda im: cv2.circle(im, (640, 360), 200, (60, 60, 60), 10)], "closed loop", None),
    ],
    ids=["Y", "loop"],
)
def test_path_topology_is_an_error_not_a_guess(strokes, message, where_px) -> None:
    camera = make_camera("1.5m-down")
    with pytest.raises(PathDetectionError, match=message) as err:
        detect_path(_tape_image(strokes), camera)
    if where_px is not None:  # the branch is reported where it is, in full-frame pixels
        got = [float(v) for v in re.findall(r"pixel \((\d+), (\d+)\)", str(err.value))[0]]
        assert math.dist(got, where_px) < 40.0, str(err.value)
        assert len(err.value.pieces_m) >= 3  # what was seen, for the overlay


def _px_distance_to_segment(px: np.ndarray, a, b) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.clip((px - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(px - (a + t[:, None] * (b - a)), axis=1)


@pytest.mark.parametrize(
    ("straight", "across"),
    [
        (((300, 200), (900, 500)), ((300, 500), (900, 200))),  # an X of equal tapes
        (((300, 360), (900, 360)), ((600, 360), (600, 600))),  # a T: a stub on the tape
    ],
    ids=["crossing", "T"],
)
def test_a_crossing_is_passed_straight_through(straight, across) -> None:
    """The strand that keeps the tangent continues; the other is seen, reported, ignored."""
    camera = make_camera("1.5m-down")
    image = _tape_image([_line(*straight), _line(*across)])
    line = detect_path(image, camera, start_near_xy_m=None)
    px = camera.project(np.column_stack([line.points_m, np.zeros(len(line.points_m))]))
    on_straight = _px_distance_to_segment(px, *straight)
    assert np.percentile(on_straight, 95) < 2.0 and on_straight.max() < 6.0
    ends = px[[0, -1]]
    assert min(math.dist(ends[0], straight[0]), math.dist(ends[1], straight[0])) < 10.0
    assert min(math.dist(ends[0], straight[1]), math.dist(ends[1], straight[1])) < 10.0
    assert len(line.others_m) >= 1
    for other in line.others_m:
        opx = camera.project(np.column_stack([other, np.zeros(len(other))]))
        assert np.median(_px_distance_to_segment(opx, *across)) < 3.0


@pytest.mark.parametrize(
    "points",
    [
        [(20, 30), (180, 30)],
        [(20, 20), (170, 120)],
        [(20 + t, 100 + 60 * math.sin(t / 25)) for t in range(0, 161, 4)],
        [(100 + 70 * math.cos(t / 20), 100 + 70 * math.sin(t / 20)) for t in range(0, 81, 2)],
    ],
    ids=["horizontal", "diagonal", "wave", "arc"],
)
def test_order_branches_walks_a_curve_end_to_end(points) -> None:
    # smooth strokes: thinning leaves one junction-free branch (sharp corners grow spurs)
    canvas = np.zeros((200, 200), np.uint8)
    cv2.polylines(canvas, [np.round(points).astype(np.int32)], False, 255, 7)
    skel = thin(canvas)
    assert np.count_nonzero(crossing_numbers(skel) >= 3) == 0
    (branch,) = order_branches(skel)
    route = branch.route_xy
    steps = np.abs(np.diff(route, axis=0)).max(axis=1)
    assert np.all(steps == 1)  # 8-connected, no jumps and no repeats
    assert len(np.unique(route, axis=0)) == len(route)
    assert not branch.closed
    # the route runs from one end of the drawn stroke to the other and covers the branch
    a, b = route[0], route[-1]
    if math.dist(a, points[0]) > math.dist(b, points[0]):
        a, b = b, a
    assert math.dist(a, points[0]) < 6 and math.dist(b, points[-1]) < 6
    gap = np.min(np.linalg.norm(branch.pixels_xy[:, None] - route[None], axis=2), axis=1)
    assert gap.max() <= 1.0


def test_order_branches_reports_a_closed_loop() -> None:
    canvas = np.zeros((200, 200), np.uint8)
    cv2.circle(canvas, (100, 100), 60, 255, 7)
    (branch,) = order_branches(thin(canvas))
    assert branch.closed
