"""Does the calibration know its own accuracy? Many calibrations of one known camera from
independent draws; for each, the floor position error at random image points (on the floor
and at the marker height) against the covariance the calibration reports.

Columns: the fraction of points whose squared Mahalanobis distance m² is within the χ²(2)
quantiles 4.61 (90 %) and 9.21 (99 %), with a 95 % bootstrap interval over the calibrations
for the first (the points of one calibration share its errors: the calibrations, not the
points, are the independent samples); the mean m² (2 when the covariance is right); median
and RMS of the reported 1-σ (√trace) and of the actual error; then the image corners with
views that leave them empty vs with corner views added.

    python benchmarks/bench_calibration.py [--draws 30] [--cases 1,2,3,4,5]

Cases: 1 corner-level noise, own poses; 2 rendered + detected, the same board poses in
every calibration (only the sensor noise drawn anew: the experiment before); 3 rendered +
detected, each calibration with board poses of its own (independent_poses); 4, 5 the image
corners from centre views only, and with four corner views added (own poses).

Measured before (30 draws, all rendered rows with the same poses in every draw, corners from
findChessboardCornersSB's own sub-pixel estimate, 2 shared cores, ~11 min; σ, errors in mm):

    case                           ≤4.61  ≤9.21  med σ  med err  RMS σ  RMS err
    12 views 45 %, corner noise    0.874  0.991  0.61   0.48     1.54   1.44
    12 views 45 %, rendered        0.729  0.972  0.13   0.13     0.27   0.38
    9 centre views, image corners  0.979  1.000  3.65   3.13     3.77   3.56
    +4 corner views, image corners 0.625  0.963  0.52   0.72     0.56   0.82

Measured after (30 draws each, cornerSubPix corners; one case per process, 2 cores):

    case                           ≤4.61   95 % CI ≤9.21   m² med σ med e RMS σ RMS e
    12 views, corner noise 0.2 px  0.899 0.85–0.95 0.991 1.91  0.60  0.44  1.87  2.05
    12 views, rendered, same poses 0.859 0.82–0.90 0.998 2.60  0.13  0.12  0.30  0.26
    12 views, rendered, own poses  0.937 0.91–0.96 0.998 1.91  0.19  0.15  0.36  0.29
      the same, SB's own corners   0.939 0.91–0.96 0.999 1.80  0.19  0.13  0.32  0.30
    9 centre views, image corners  0.933 0.88–0.98 0.992 1.96  3.73  2.44  4.83  4.68
    +4 corner views, image corners 0.900 0.84–0.95 0.975 1.91  0.61  0.38  0.68  0.64
(m²: its mean; e: the actual error; the SB row with calibration/boards.py's _refine_saddles
bypassed, the same 30 draws)

The rendered rows failed because the draws were not independent: the corner detector's
error on a rendered view is mostly a bias set by the board's pose (findChessboardCornersSB:
0.02–0.09 px per coordinate, against 0.006–0.02 px of sensor noise; up to 0.09 px of it a
shift of the whole view), so thirty calibrations from the same poses made the same error
thirty times (still so with cornerSubPix: "same poses", mean m² 2.60). With poses of their
own the covariance holds at this camera with either corner estimate. At 640x360
(tests/test_calibration_uncertainty.py) SB's own estimate also biased the intrinsics the
same way in every calibration (cx −0.52 px, t = −6.4; their χ² mean 21.8 for dof 9), which
cornerSubPix does not (8.4; calibration/boards.py).

The fraction's sampling error at 30 calibrations is a few hundredths (the points of one
calibration share its errors): another 30 own-pose calibrations of this set-up with SB's
corners gave 0.888 / 0.990, and corner-level noise over 100 gave 0.893 / 0.986 with the
parameters' χ² on target (intrinsics 9.44 of 9, floor pose 6.11 of 6).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from wmrtrack.calibration.boards import CharucoSpec, ChessboardSpec
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.uncertainty import point_covariances
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, calibration_poses, pose_in_view
from wmrtrack.drivers.sim.synthetic_calibration import (
    NoisyRenders,
    calibrate_draw,
    floor_board_pose,
    independent_poses,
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


def corner_poses(cam: CameraModel, rng: np.random.Generator) -> list[BoardPose]:
    w, h = cam.image_size
    x0, _, x1, _ = CHESS.extent_m()
    dist = cam.fx * (x1 - x0) / (0.3 * w)
    out = []
    for u, v in ((0.18, 0.22), (0.82, 0.22), (0.18, 0.78), (0.82, 0.78)):
        tx, ty = rng.uniform(-0.5, 0.5, 2)
        out.append(pose_in_view(cam, CHESS, (u * w, v * h), dist, tx, ty))
    return out


def shared(views: list[BoardPose]):
    """The same poses in every calibration (the floor board where the axis meets it)."""

    def poses(cam: CameraModel, rng: np.random.Generator):
        return views, floor_board_pose(cam, FLOOR)

    return poses


def own(n_views: int, fill: float, with_corners: bool = False):
    """Board poses of its own for every calibration."""

    def poses(cam: CameraModel, rng: np.random.Generator):
        _, floor = independent_poses(cam, CHESS, 0, FLOOR, rng)
        views = calibration_poses(cam, CHESS, n_views, seed=int(rng.integers(2**31)), fill=fill)
        return views + (corner_poses(cam, rng) if with_corners else []), floor

    return poses


def bootstrap(per_draw: list[np.ndarray], q: float, n: int = 2000) -> tuple[float, float]:
    """95 % interval of the fraction m² ≤ q, resampling whole calibrations."""
    rng = np.random.default_rng(0)
    fractions = []
    for _ in range(n):
        pick = rng.integers(0, len(per_draw), len(per_draw))
        fractions.append(np.mean(np.concatenate([per_draw[i] for i in pick]) <= q))
    lo, hi = np.percentile(fractions, [2.5, 97.5])
    return float(lo), float(hi)


def honesty(label: str, poses_of, draws: int, rendered: bool, px_fn, same_poses: bool) -> None:
    cam = camera()
    # the same poses every time: each view rendered once, only its noise drawn anew
    renders = NoisyRenders(cam, cache=same_poses) if rendered else None
    rng = np.random.default_rng(11)
    per_draw, err, sig = [], [], []
    t0 = time.perf_counter()
    for _ in range(draws):
        views, fpose = poses_of(cam, rng)
        truth = truth_in_board_frame(cam, fpose)
        try:
            draw = calibrate_draw(cam, CHESS, views, FLOOR, fpose, rng, 0.2, renders)
        except (CalibrationError, RuntimeError) as exc:  # views the detector missed: say so
            print(f"  ({label}: draw skipped: {exc})")
            continue
        px = px_fn(cam, rng)
        m2 = []
        for h in HEIGHTS_M:
            e = (draw.camera.intersect_plane(px, h) - truth.intersect_plane(px, h))[:, :2]
            c = point_covariances(draw.camera, draw.floor.covariance, px, h)
            ok = np.all(np.isfinite(e), axis=1)
            m2 += list(np.einsum("ki,kij,kj->k", e[ok], np.linalg.inv(c[ok]), e[ok]))
            err += list(np.linalg.norm(e[ok], axis=1))
            sig += list(np.sqrt(np.trace(c[ok], axis1=1, axis2=2)))
        per_draw.append(np.array(m2))
    m2 = np.concatenate(per_draw)
    err, sig = 1e3 * np.array(err), 1e3 * np.array(sig)
    lo, hi = bootstrap(per_draw, 4.61)
    print(
        f"{label:34} {len(per_draw):5d} {len(m2):6d} {np.mean(m2 <= 4.61):7.3f} "
        f"{f'{lo:.2f}–{hi:.2f}':>10} {np.mean(m2 <= 9.21):7.3f} {np.mean(m2):6.2f} "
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
    ap.add_argument("--cases", default="1,2,3,4,5", help="comma-separated case numbers")
    args = ap.parse_args()
    cam = camera()
    cases = {
        1: ("12 views 45 %, corner noise 0.2 px", own(12, 0.45), False, random_px, False),
        2: (
            "12 views 45 %, rendered, same poses",
            shared(calibration_poses(cam, CHESS, 12, seed=1, fill=0.45)),
            True,
            random_px,
            True,
        ),
        3: ("12 views 45 %, rendered, own poses", own(12, 0.45), True, random_px, False),
        4: ("9 centre views, image corners", own(9, 0.3), True, corner_px, False),
        5: (
            "+4 corner views, image corners",
            own(9, 0.3, with_corners=True),
            True,
            corner_px,
            False,
        ),
    }
    print("camera 2.2 m up, 15° tilt, f 1000 px, k1 −0.3; 9x6 chessboard, A0 ChArUco on the floor")
    print(
        f"{'case':34} {'draws':>5} {'points':>6} {'≤4.61':>7} {'95 % CI':>10} {'≤9.21':>7} "
        f"{'mean m²':>6} {'med σ mm':>8} {'med err':>8} {'RMS σ':>8} {'RMS err':>8} {'time s':>6}"
    )
    for k in (int(c) for c in args.cases.split(",")):
        honesty(*cases[k][:2], args.draws, *cases[k][2:])


if __name__ == "__main__":
    main()
