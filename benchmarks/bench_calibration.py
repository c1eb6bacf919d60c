"""Does the calibration know its own accuracy? Many calibrations of one known camera from
independent noise draws; for each, the floor position error at random image points (on the
floor and at the marker height) against the covariance the calibration reports.

Columns: the fraction of points whose squared Mahalanobis distance is within the χ²(2)
quantiles 4.61 (90 %) and 9.21 (99 %); median and RMS of the reported 1-σ (√trace) and of
the actual error; then the image corners with views that leave them empty vs with corner
views added.

    python benchmarks/bench_calibration.py [--draws 30]

Measured (30 draws, 2 shared cores, ~11 min; σ and errors in mm):

    case                           ≤4.61  ≤9.21  Σ×2: ≤4.61 ≤9.21  med σ  med err  RMS σ  RMS err
    12 views 45 %, corner noise    0.874  0.991  0.991      1.000  0.61   0.48     1.54   1.44
    12 views 45 %, rendered        0.729  0.972  0.972      1.000  0.13   0.13     0.27   0.38
    9 centre views, image corners  0.979  1.000  1.000      1.000  3.65   3.13     3.77   3.56
    +4 corner views, image corners 0.625  0.963  0.963      1.000  0.52   0.72     0.56   0.82

With corner-level noise the covariance is about right (0.874 at this camera; 0.935 in the
test's f = 900 px set-up). With rendered views it is too small by about √2: the renderer's
and the corner detector's bias is the same in every draw (only the sensor noise differs),
so it does not average out the way the covariance assumes; doubling Σ covers it.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from wmrtrack.calibration.boards import CharucoSpec, ChessboardSpec
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.uncertainty import point_covariances
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, calibration_poses, pose_in_view
from wmrtrack.drivers.sim.synthetic_calibration import (
    NoisyRenders,
    calibrate_draw,
    truth_in_board_frame,
)

CHESS = ChessboardSpec(9, 6, 0.03)
FLOOR = CharucoSpec(8, 6, 0.15, 0.11, "DICT_4X4_50")
HEIGHTS_M = (0.0, 0.15)


def camera() -> CameraModel:
    return CameraModel.looking_at(
        (0.0, -0.6, 2.2),
        tilt_rad=math.radians(15),
        focal_px=1000,
        dist_coeffs=(-0.3, 0.1, 0.001, -0.001, 0.0),
    )


def floor_pose(cam: CameraModel) -> BoardPose:
    x0, y0, x1, y1 = FLOOR.extent_m()
    hit = cam.intersect_plane(np.array([[cam.cx, cam.cy]]))[0]
    return BoardPose.on_floor(hit[0] - 0.5 * (x0 + x1), hit[1] + 0.5 * (y0 + y1))


def corner_poses(cam: CameraModel, rng: np.random.Generator) -> list[BoardPose]:
    w, h = cam.image_size
    x0, _, x1, _ = CHESS.extent_m()
    dist = cam.fx * (x1 - x0) / (0.3 * w)
    out = []
    for u, v in ((0.18, 0.22), (0.82, 0.22), (0.18, 0.78), (0.82, 0.78)):
        tx, ty = rng.uniform(-0.5, 0.5, 2)
        out.append(pose_in_view(cam, CHESS, (u * w, v * h), dist, tx, ty))
    return out


def honesty(label: str, poses, draws: int, rendered: bool, px_fn) -> None:
    cam = camera()
    fpose = floor_pose(cam)
    truth = truth_in_board_frame(cam, fpose)
    renders = NoisyRenders(cam) if rendered else None
    rng = np.random.default_rng(11)
    m2, err, sig = [], [], []
    t0 = time.perf_counter()
    done = 0
    for _ in range(draws):
        try:
            draw = calibrate_draw(cam, CHESS, poses, FLOOR, fpose, rng, 0.2, renders)
        except Exception as exc:  # a draw whose views the detector missed: say so, go on
            print(f"  ({label}: draw skipped: {exc})")
            continue
        done += 1
        px = px_fn(cam, rng)
        for h in HEIGHTS_M:
            e = (draw.camera.intersect_plane(px, h) - truth.intersect_plane(px, h))[:, :2]
            c = point_covariances(draw.camera, draw.floor.covariance, px, h)
            ok = np.all(np.isfinite(e), axis=1)
            m2 += list(np.einsum("ki,kij,kj->k", e[ok], np.linalg.inv(c[ok]), e[ok]))
            err += list(np.linalg.norm(e[ok], axis=1))
            sig += list(np.sqrt(np.trace(c[ok], axis1=1, axis2=2)))
    m2, err, sig = np.array(m2), 1e3 * np.array(err), 1e3 * np.array(sig)
    print(
        f"{label:34} {done:5d} {len(m2):6d} {np.mean(m2 <= 4.61):7.3f} {np.mean(m2 <= 9.21):7.3f} "
        f"{np.mean(m2 <= 2 * 4.61):7.3f} {np.mean(m2 <= 2 * 9.21):7.3f} "
        f"{np.median(sig):8.2f} {np.median(err):8.2f} {math.sqrt(np.mean(sig**2)):8.2f} "
        f"{math.sqrt(np.mean(err**2)):8.2f} {time.perf_counter() - t0:6.0f}"
    )


def random_px(cam: CameraModel, rng: np.random.Generator) -> np.ndarray:
    w, h = cam.image_size
    return np.column_stack([rng.uniform(20, w - 20, 20), rng.uniform(20, h - 20, 20)])


def corner_px(cam: CameraModel, rng: np.random.Generator) -> np.ndarray:
    w, h = cam.image_size
    return np.array([[80, 60], [w - 80, 60], [80, h - 60], [w - 80, h - 60]], float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=30)
    args = ap.parse_args()
    cam = camera()
    standard = calibration_poses(cam, CHESS, 12, seed=1, fill=0.45)
    centre = calibration_poses(cam, CHESS, 9, seed=1, fill=0.3)
    with_corners = centre + corner_poses(cam, np.random.default_rng(5))
    print("camera 2.2 m up, 15° tilt, f 1000 px, k1 −0.3; 9x6 chessboard, A0 ChArUco on the floor")
    print(
        f"{'case':34} {'draws':>5} {'points':>6} {'≤4.61':>7} {'≤9.21':>7} {'Σ×2: ≤4.61':>7} "
        f"{'≤9.21':>7} {'med σ mm':>8} "
        f"{'med err':>8} {'RMS σ':>8} {'RMS err':>8} {'time s':>6}"
    )
    honesty("12 views 45 %, corner noise 0.2 px", standard, args.draws, False, random_px)
    honesty("12 views 45 %, rendered + detected", standard, args.draws, True, random_px)
    honesty("9 centre views, image corners", centre, args.draws, True, corner_px)
    honesty("+4 corner views, image corners", with_corners, args.draws, True, corner_px)


if __name__ == "__main__":
    main()
