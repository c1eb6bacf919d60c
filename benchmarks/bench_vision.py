"""Vision speed and accuracy on synthetic 1280×720 frames, one core.

Run: python benchmarks/bench_vision.py [--repeats N] [--speed-poses N] [--poses N]

Speed (targets of issue 4: marker ≤ 4 ms, path ≤ 10 ms per frame): median and 90th
percentile over several robot poses along the path (``--speed-poses``) of the marker search
over the whole frame, the marker search in the tracking window the loop
uses (roi_around the previous detection), and the path line with the robot masked out; each
also as a ratio to a baseline of known cost timed in the same run on the same frame, a 5×5
Gaussian blur of the BGR image (as benchmarks/bench_renderer.py), so a loaded or slower
machine can be told from a slower detector.

Accuracy: per degradation level (clean, mild, medium, hard) over three camera setups
(1.5 m looking down, 2.2 m tilted 15°, 3 m tilted 30°, real distortion), marker poses over
the whole view (a third within 30 px of the border): detections / frames with the marker
fully visible, position and heading error; the path centreline with the robot on the tape:
distance to the truth where the tape is seen, and the length error.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import cv2
import numpy as np

from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import Pose, wrap_angle
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene
from wmrtrack.drivers.sim.synthetic_setups import (
    LEVELS,
    SETUPS,
    make_camera,
    poses_over_view,
    view_path,
)
from wmrtrack.vision.marker import MarkerDetector, roi_around
from wmrtrack.vision.path_line import TapeSpec, detect_path, robot_exclusion_px

MARKER_TARGET_MS = 4.0
PATH_TARGET_MS = 10.0
ROBOT_RADIUS_M = 0.17
DARK = TapeSpec(polarity="dark")  # the appearance "auto" finds on these frames


def times_ms(fn, repeats: int) -> list[float]:
    fn()  # warm caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def time_setup(setup: str, repeats: int, n_poses: int) -> list[tuple[str, float, float, float]]:
    """(what, median ms, p90 ms, target ms) over ``n_poses`` mild frames, baseline first.

    The robot stands at ``n_poses`` places along the path (it hides a different stretch of
    tape each time, and the marker is seen at a different place in the view); every pose
    is timed ``repeats`` times and the median and 90th percentile are over all of them.
    """
    camera = make_camera(setup)
    path = view_path(camera)
    scene = SyntheticScene(camera, path.points_m, degradation=LEVELS["mild"], seed=3)
    detector = MarkerDetector(camera)
    per_pose = max(1, repeats // n_poses)
    base, whole, tracked, line, auto = [], [], [], [], []
    for k in range(n_poses):
        ref = path.at((0.1 + 0.8 * k / max(1, n_poses - 1)) * path.length_m)
        image, _ = scene.render(Pose(ref.x_m, ref.y_m, ref.heading_rad), t_s=k / 30.0)
        det = detector.detect(image, t_s=0.0)
        if det is None:
            continue
        roi = roi_around(det, camera.image_size)
        exclude = [robot_exclusion_px(camera, det.centre_m, ROBOT_RADIUS_M, 0.15)]
        start = (det.pose.x_m, det.pose.y_m)
        base += times_ms(lambda im=image: cv2.GaussianBlur(im, (5, 5), 0), per_pose)
        whole += times_ms(lambda im=image: detector.detect(im, 0.0), per_pose)
        tracked += times_ms(lambda im=image, r=roi: detector.detect(im, 0.0, roi=r), per_pose)
        line += times_ms(
            lambda im=image, s=start, e=exclude: detect_path(
                im, camera, DARK, start_near_xy_m=s, exclude_px=e
            ),
            per_pose,
        )
        auto += times_ms(
            lambda im=image, s=start, e=exclude: detect_path(
                im, camera, start_near_xy_m=s, exclude_px=e
            ),
            per_pose,
        )
    if not base:
        return []
    rows = [("baseline GaussianBlur", base, 0.0), ("marker, whole frame", whole, MARKER_TARGET_MS)]
    rows += [("marker, tracking ROI", tracked, MARKER_TARGET_MS)]
    rows += [("path, robot masked", line, PATH_TARGET_MS)]
    # polarity "auto" (the default) measures the tape's appearance first; the loop pays it
    # once, at start-up, and the live re-check uses the appearance found then
    rows += [("path, appearance auto", auto, 0.0)]
    return [(name, statistics.median(t), p90(t), target) for name, t, target in rows]


def speed_table(repeats: int, n_poses: int) -> None:
    print(
        f"speed, one core, {n_poses} robot poses per setup, {repeats} timings per row "
        "(ratio: median / median 5x5 GaussianBlur of the same frames)"
    )
    print(f"{'setup':<12}{'what':<22}{'median':>8}{'p90':>8}{'ratio':>8}{'target':>8}  ok")
    for setup in SETUPS:
        rows = time_setup(setup, repeats, n_poses)
        if not rows:
            print(f"{setup:<12}marker not found: no timing")
            continue
        base = rows[0][1]
        for k, (name, ms, ms90, target) in enumerate(rows):
            label = setup if k == 0 else ""
            if k == 0:
                print(f"{label:<12}{name:<22}{ms:8.2f}{ms90:8.2f}{1.0:8.2f}")
                continue
            if target <= 0.0:  # measured, no target of its own
                print(f"{label:<12}{name:<22}{ms:8.2f}{ms90:8.2f}{ms / base:8.2f}{'-':>8}")
                continue
            ok = "yes" if ms <= target else "NO"
            print(f"{label:<12}{name:<22}{ms:8.2f}{ms90:8.2f}{ms / base:8.2f}{target:8.1f}  {ok}")


def marker_accuracy(level: str, n_poses: int) -> str:
    pos, head, missed, visible = [], [], 0, 0
    for setup in SETUPS:
        camera = make_camera(setup)
        scene = SyntheticScene(camera, None, marker=MarkerSpec(), degradation=LEVELS[level])
        detector = MarkerDetector(camera)
        for i, pose in enumerate(poses_over_view(camera, n_poses, seed=0)):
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
    p, h = 1e3 * np.array(pos), np.degrees(head)
    return (
        f"{visible - missed:>4}/{visible:<4}{p.mean():9.3f}{p.max():8.3f}"
        f"{h.mean():10.3f}{h.max():8.3f}"
    )


def path_accuracy(level: str) -> str:
    seen_all, lengths, failed = [], [], 0
    for setup in SETUPS:
        camera = make_camera(setup)
        path = view_path(camera)
        scene = SyntheticScene(camera, path.points_m, degradation=LEVELS[level], seed=3)
        ref = path.at(0.45 * path.length_m)
        image, _ = scene.render(Pose(ref.x_m, ref.y_m, ref.heading_rad))
        det = MarkerDetector(camera).detect(image, t_s=0.0)
        if det is None:
            failed += 1
            continue
        exclude = [robot_exclusion_px(camera, det.centre_m, ROBOT_RADIUS_M, 0.15)]
        line = detect_path(
            image, camera, start_near_xy_m=(det.pose.x_m, det.pose.y_m), exclude_px=exclude
        )
        dist = path.distance_to(line.points_m[:, 0], line.points_m[:, 1])
        s = np.arange(len(dist)) * 0.005
        bridged = np.zeros(len(dist), dtype=bool)
        for a, b in line.gaps_m:
            bridged |= (s >= a) & (s <= b)
        seen_all.append(dist[~bridged])
        lengths.append(100.0 * (line.length_m / path.length_m - 1.0))
    if not seen_all:
        return "   no path measured"
    seen = 1e3 * np.concatenate(seen_all)
    worst_len = max(lengths, key=abs)
    note = f"  ({failed} setup(s) without a marker)" if failed else ""
    return f"{seen.mean():9.2f}{seen.max():8.2f}{worst_len:+10.2f}{note}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=40, help="timings per row and setup")
    parser.add_argument("--speed-poses", type=int, default=8, help="robot poses timed per setup")
    parser.add_argument("--poses", type=int, default=12, help="marker poses per setup")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    speed_table(args.repeats, args.speed_poses)
    print(f"\nmarker accuracy, {len(SETUPS)} setups x {args.poses} poses (errors mm / deg)")
    print(f"{'level':<8}{'found':>9}{'pos mean':>9}{'max':>8}{'head mean':>10}{'max':>8}")
    for level in LEVELS:
        print(f"{level:<8}{marker_accuracy(level, args.poses)}")
    print("\npath with the robot on the tape: distance where seen [mm], worst length error [%]")
    print(f"{'level':<8}{'mean':>9}{'max':>8}{'length':>10}")
    for level in LEVELS:
        print(f"{level:<8}{path_accuracy(level)}")


if __name__ == "__main__":
    main()
