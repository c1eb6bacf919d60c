"""Calibrations of a known camera from noisy views: to check what the calibration says about
its own accuracy against what it really is (tests/test_calibration_uncertainty.py,
benchmarks/bench_calibration.py).

Two ways to make a view: the board's corners projected through the true camera plus
Gaussian noise (fast: what the covariance propagation assumes), or :class:`NoisyRenders`:
the image rendered once (blurred), a fresh draw of sensor noise added for each calibration,
and the board detected in it as `calibrate` would.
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


class NoisyRenders:
    """Rendered board views with independent sensor noise per draw (the render is cached:
    only the noise differs between draws)."""

    def __init__(self, camera: CameraModel, noise_sigma: float = 2.0, blur_px: float = 0.6):
        from wmrtrack.drivers.sim.synthetic_camera import Degradation, SyntheticScene

        self._scene = SyntheticScene(camera, None, degradation=Degradation(blur_px=blur_px))
        self._noise = noise_sigma
        self._cache: dict[int, np.ndarray] = {}

    def view(
        self, board: BoardSpec, pose: BoardPose, rng: np.random.Generator
    ) -> BoardDetection | None:
        key = id(pose)
        if key not in self._cache:
            self._cache[key] = self._scene.render_board(board, pose)[0].astype(np.float32)
        clean = self._cache[key]
        noisy = clean + rng.normal(0.0, self._noise, clean.shape).astype(np.float32)
        return detect_board(np.clip(noisy, 0, 255).astype(np.uint8), board)


def calibrate_draw(
    camera: CameraModel,
    board: BoardSpec,
    poses: list[BoardPose],
    floor_board: BoardSpec,
    floor_pose: BoardPose,
    rng: np.random.Generator,
    noise_px: float = 0.2,
    renders: NoisyRenders | None = None,
) -> CalibrationDraw:
    """One calibration (intrinsics from ``poses``, floor from the floor board) from one
    noise draw: rendered and detected with ``renders``, else corner-level noise of
    ``noise_px``."""

    def view(b: BoardSpec, pose: BoardPose) -> BoardDetection | None:
        if renders is None:
            return corner_view(camera, b, pose, noise_px, rng)
        return renders.view(b, pose, rng)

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
