"""Calibrations of a known camera from noisy views: to check what the calibration says about
its own accuracy against what it really is (tests/test_calibration_uncertainty.py,
benchmarks/bench_calibration.py).

Two ways to make a view: ``corners`` projects the board's corners through the true camera
and adds Gaussian noise (fast: what the covariance propagation assumes), ``rendered``
renders the image with the synthetic camera's noise and detects the board in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import BoardDetection, BoardSpec, detect_board
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.floor import FloorResult, floor_extrinsics
from wmrtrack.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from wmrtrack.drivers.sim.synthetic_boards import BoardPose


@dataclass(frozen=True)
class CalibrationDraw:
    intrinsics: IntrinsicsResult
    floor: FloorResult

    @property
    def camera(self) -> CameraModel:
        return self.floor.camera


def corner_view(
    camera: CameraModel,
    board: BoardSpec,
    pose: BoardPose,
    noise_px: float,
    rng: np.random.Generator,
) -> BoardDetection | None:
    """The board's corners seen at ``pose`` with Gaussian noise; the ones inside the image."""
    obj = board.object_points()
    px = camera.project(pose.to_floor(obj))
    w, h = camera.image_size
    inside = np.all(np.isfinite(px), axis=1)
    inside &= (px[:, 0] >= 2) & (px[:, 0] <= w - 3) & (px[:, 1] >= 2) & (px[:, 1] <= h - 3)
    if inside.sum() < 6:
        return None
    noisy = px[inside] + rng.normal(0.0, noise_px, (int(inside.sum()), 2))
    return BoardDetection(noisy, obj[inside], np.flatnonzero(inside))


def calibrate_draw(
    camera: CameraModel,
    board: BoardSpec,
    poses: list[BoardPose],
    floor_board: BoardSpec,
    floor_pose: BoardPose,
    rng: np.random.Generator,
    noise_px: float = 0.2,
    scene=None,
) -> CalibrationDraw:
    """One calibration (intrinsics from ``poses``, floor from the floor board) from one
    noise draw. With ``scene`` (a SyntheticScene with noise) the views are rendered and
    detected, else corner-level noise of ``noise_px``."""

    def view(b: BoardSpec, pose: BoardPose) -> BoardDetection | None:
        if scene is None:
            return corner_view(camera, b, pose, noise_px, rng)
        image, _ = scene.render_board(b, pose, t_s=float(rng.uniform(0, 1e6)))
        return detect_board(image, b)

    detections = [view(board, p) for p in poses]
    intr = calibrate_intrinsics(detections, camera.image_size, min_views=4)
    floor_det = view(floor_board, floor_pose)
    if floor_det is None:
        raise RuntimeError("floor board not seen")
    model = CameraModel(
        intr.camera_matrix, intr.dist_coeffs, camera.image_size, np.zeros(3), np.zeros(3)
    )
    floor = floor_extrinsics(model, floor_det, intr.covariance)
    return CalibrationDraw(intr, floor)


def truth_in_board_frame(camera: CameraModel, floor_pose: BoardPose) -> CameraModel:
    """The true camera expressed in the floor frame the floor board defines."""
    to_scene = floor_pose.rotation @ np.diag([1.0, -1.0, -1.0])  # board-floor → scene
    rot = camera.rotation @ to_scene
    tvec = camera.tvec + camera.rotation @ floor_pose.translation_m
    return camera.with_extrinsics(cv2.Rodrigues(rot)[0].reshape(3), tvec)
