"""Calibration boards for the synthetic camera: their printed shapes and poses in view.

Shapes are polygons in the board frame of :mod:`wmrtrack.calibration.boards`; a pose is the
board → floor transform X_floor = R·X_board + t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import (
    BOARD_TO_FLOOR_ON_FLOOR,
    BoardSpec,
    CharucoSpec,
    marker_bits,
)
from wmrtrack.calibration.camera import CameraModel

WHITE = (235, 235, 235)
BLACK = (25, 25, 25)


@dataclass(frozen=True)
class BoardPose:
    """Board → floor: X_floor = rotation · X_board + translation_m."""

    rotation: np.ndarray  # (3, 3)
    translation_m: np.ndarray  # (3,)

    @classmethod
    def on_floor(cls, x_m: float = 0.0, y_m: float = 0.0, yaw_rad: float = 0.0) -> BoardPose:
        """Face up on the floor, origin at (x, y), board x turned by ``yaw_rad`` from floor x.

        With the defaults the board defines the floor frame itself.
        """
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(rz @ BOARD_TO_FLOOR_ON_FLOOR, np.array([x_m, y_m, 0.0]))

    def to_floor(self, points_board_m: np.ndarray) -> np.ndarray:
        return np.asarray(points_board_m) @ self.rotation.T + self.translation_m


def board_polygons(board: BoardSpec, margin_squares: float = 1.0) -> list[tuple[np.ndarray, tuple]]:
    """The printed board as (corners (M, 3) in the board frame, BGR colour), paint order."""
    x0, y0, x1, y1 = board.extent_m()
    m = margin_squares * board.square_m
    plate = np.array(
        [[x0 - m, y0 - m, 0], [x1 + m, y0 - m, 0], [x1 + m, y1 + m, 0], [x0 - m, y1 + m, 0]]
    )
    polys: list[tuple[np.ndarray, tuple]] = [(plate.astype(np.float64), WHITE)]
    polys += [(sq, BLACK) for sq in board.black_squares()]
    if isinstance(board, CharucoSpec):
        for marker_id, corners in board.markers():
            polys += marker_polygons(board.dictionary, marker_id, corners, with_quiet_zone=False)
    return polys


def marker_polygons(
    dictionary: str, marker_id: int, corners: np.ndarray, with_quiet_zone: bool = True
) -> list[tuple[np.ndarray, tuple]]:
    """An ArUco marker whose black square has the given corners (4, 3), ArUco order.

    White cells are merged into horizontal runs so that neighbouring cells leave no seam.
    With ``with_quiet_zone`` a white margin one cell wide is painted first.
    """
    bits = marker_bits(dictionary, marker_id)
    n = bits.shape[0]
    c0, c1, _, c3 = (np.asarray(c, dtype=np.float64) for c in corners)
    ex = (c1 - c0) / n  # one cell along the marker's rows
    ey = (c3 - c0) / n  # one cell down its columns

    def quad(u0: float, v0: float, u1: float, v1: float) -> np.ndarray:
        return np.array(
            [
                c0 + u0 * ex + v0 * ey,
                c0 + u1 * ex + v0 * ey,
                c0 + u1 * ex + v1 * ey,
                c0 + u0 * ex + v1 * ey,
            ]
        )

    polys: list[tuple[np.ndarray, tuple]] = []
    if with_quiet_zone:
        polys.append((quad(-1, -1, n + 1, n + 1), WHITE))
    polys.append((quad(0, 0, n, n), BLACK))
    for r in range(n):
        row = bits[r]
        c = 0
        while c < n:
            if row[c]:
                start = c
                while c < n and row[c]:
                    c += 1
                polys.append((quad(start, r, c, r + 1), WHITE))
            else:
                c += 1
    return polys


def pose_in_view(
    camera: CameraModel,
    board: BoardSpec,
    centre_px: tuple[float, float],
    distance_m: float,
    tilt_x_rad: float = 0.0,
    tilt_y_rad: float = 0.0,
    spin_rad: float = 0.0,
) -> BoardPose:
    """A board held in the air: its centre on the ray of ``centre_px`` at ``distance_m``.

    With zero angles the board faces the camera squarely (board z along the optical axis,
    board x along the image's x); the tilts turn it about its own x and y axes, ``spin``
    about its normal.
    """
    x0, y0, x1, y1 = board.extent_m()
    centre_board = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    xy = camera.undistort_pixels(np.array([centre_px], dtype=np.float64))[0]
    ray = np.array([xy[0], xy[1], 1.0])
    centre_cam = ray / np.linalg.norm(ray) * distance_m
    r_tilt = (
        cv2.Rodrigues(np.array([tilt_x_rad, 0.0, 0.0]))[0]
        @ cv2.Rodrigues(np.array([0.0, tilt_y_rad, 0.0]))[0]
    )
    r_spin = cv2.Rodrigues(np.array([0.0, 0.0, spin_rad]))[0]
    r_board_cam = r_tilt @ r_spin
    t_board_cam = centre_cam - r_board_cam @ centre_board
    # board → camera → floor
    r_cf = camera.rotation.T
    rotation = r_cf @ r_board_cam
    translation = r_cf @ (t_board_cam - camera.tvec)
    return BoardPose(rotation, translation)


def calibration_poses(
    camera: CameraModel,
    board: BoardSpec,
    n_views: int,
    seed: int = 0,
    fill: float = 0.3,
    max_tilt_rad: float = 0.6,
) -> list[BoardPose]:
    """Board poses in the air for an intrinsics calibration, spread over the image.

    Centres walk a grid over the image (corners included, where distortion shows most);
    each board spans about ``fill`` of the image width and is tilted by up to
    ``max_tilt_rad`` about both its axes, seeded.
    """
    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    x0, _, x1, _ = board.extent_m()
    distance = camera.fx * (x1 - x0) / (fill * w)
    grid = [(u, v) for v in (0.3, 0.5, 0.7) for u in (0.3, 0.5, 0.7)]
    poses = []
    for i in range(n_views):
        gu, gv = grid[i % len(grid)]
        centre = (gu * w + rng.uniform(-0.03, 0.03) * w, gv * h + rng.uniform(-0.03, 0.03) * h)
        tx, ty = rng.uniform(-max_tilt_rad, max_tilt_rad, 2)
        # keep at least a moderate tilt: fronto-parallel views say little about focal length
        if abs(tx) + abs(ty) < 0.3 * max_tilt_rad:
            tx = 0.5 * max_tilt_rad * np.sign(tx or 1.0)
        spin = rng.uniform(-0.3, 0.3)
        dist = distance * rng.uniform(0.9, 1.15)
        poses.append(pose_in_view(camera, board, centre, dist, tx, ty, spin))
    return poses
