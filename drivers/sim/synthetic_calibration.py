"""Calibrations of a known camera from noisy views: to check what the calibration says about
its own accuracy against what it really is (tests/test_calibration_uncertainty.py,
benchmarks/bench_calibration.py).

Two ways to make a view: the board's corners projected through the true camera plus
Gaussian noise (fast: what the covariance propagation assumes), or :class:`NoisyRenders`:
the image rendered (blurred), a fresh draw of sensor noise added, and the board detected in
it as `calibrate` would.

Independent calibrations need independent board poses as well as independent noise
(:func:`independent_poses`): the corner detector's error on a rendered view is mostly a
bias fixed by the view's pose (about 0.02–0.09 px, against 0.01 px of noise; a shift of the
whole view alone reaches 0.09 px), so calibrations that share their poses share their
errors, and their scatter says nothing about the reported covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import BoardDetection, BoardSpec, detect_board
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.floor import FloorResult, floor_extrinsics
from wmrtrack.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, calibration_poses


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
    """Rendered board views with independent sensor noise per draw.

    With ``cache`` a view rendered before (same board, same pose) is reused and only its
    noise drawn anew: for draws that share their poses. Without it nothing is kept (draws
    with poses of their own would only fill the cache).
    """

    def __init__(
        self,
        camera: CameraModel,
        noise_sigma: float = 2.0,
        blur_px: float = 0.6,
        cache: bool = True,
    ):
        from wmrtrack.drivers.sim.synthetic_camera import Degradation, SyntheticScene

        self._scene = SyntheticScene(camera, None, degradation=Degradation(blur_px=blur_px))
        self._noise = noise_sigma
        self._cache: dict[tuple, np.ndarray] | None = {} if cache else None

    def view(
        self, board: BoardSpec, pose: BoardPose, rng: np.random.Generator
    ) -> BoardDetection | None:
        # keyed by value: an id() is reused once its pose is collected
        key = (board, pose.rotation.tobytes(), pose.translation_m.tobytes())
        clean = None if self._cache is None else self._cache.get(key)
        if clean is None:
            clean = self._scene.render_board(board, pose)[0].astype(np.float32)
            if self._cache is not None:
                self._cache[key] = clean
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


def floor_board_pose(
    camera: CameraModel,
    floor_board: BoardSpec,
    shift_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
) -> BoardPose:
    """The floor board face up, centred where the optical axis meets the floor (moved by
    ``shift_m``) and turned by ``yaw_rad`` about its centre."""
    x0, y0, x1, y1 = floor_board.extent_m()
    hit = camera.intersect_plane(np.array([[camera.cx, camera.cy]]))[0]
    rotation = BoardPose.on_floor(yaw_rad=yaw_rad).rotation
    # the board's centre (board frame) lands on the hit point moved by shift_m
    centre_board = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    target = np.array([hit[0] + shift_m[0], hit[1] + shift_m[1], 0.0])
    return BoardPose(rotation, target - rotation @ centre_board)


def independent_poses(
    camera: CameraModel,
    board: BoardSpec,
    n_views: int,
    floor_board: BoardSpec,
    rng: np.random.Generator,
    fill: float = 0.45,
    floor_shift_m: float = 0.15,
    floor_yaw_rad: float = 0.3,
) -> tuple[list[BoardPose], BoardPose]:
    """One calibration's board poses of its own: the views of :func:`calibration_poses`
    from a fresh seed, and the floor board moved by up to ``floor_shift_m`` and turned by
    up to ``floor_yaw_rad``, all from ``rng``."""
    views = calibration_poses(camera, board, n_views, seed=int(rng.integers(2**31)), fill=fill)
    shift = (rng.uniform(-floor_shift_m, floor_shift_m), rng.uniform(-floor_shift_m, floor_shift_m))
    floor = floor_board_pose(camera, floor_board, shift, rng.uniform(-floor_yaw_rad, floor_yaw_rad))
    return views, floor


def truth_in_board_frame(camera: CameraModel, floor_pose: BoardPose) -> CameraModel:
    """The true camera expressed in the floor frame the floor board defines."""
    to_scene = floor_pose.rotation @ np.diag([1.0, -1.0, -1.0])  # board-floor → scene
    rot = camera.rotation @ to_scene
    tvec = camera.tvec + camera.rotation @ floor_pose.translation_m
    return camera.with_extrinsics(cv2.Rodrigues(rot)[0].reshape(3), tvec)
