"""Calibration boards: geometry in the board frame, and detection in an image.

Board frame (OpenCV's): origin at the board's origin corner, x along the first row, y along
the first column (downward in the board's printed image), z = x × y pointing *into* the
board. A board lying face up on the floor therefore has its z pointing down; the floor
frame is the board frame turned half a turn about x (see :data:`BOARD_TO_FLOOR_ON_FLOOR`).

- Chessboard: ``cols`` × ``rows`` *inner* corners; origin at the first inner corner.
- ChArUco: ``squares_x`` × ``squares_y`` squares, markers in the white squares, OpenCV's
  layout (square (0, 0) black); origin at the board's outer corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# X_floor = R · X_board for a board lying face up on the floor at the floor origin
BOARD_TO_FLOOR_ON_FLOOR = np.diag([1.0, -1.0, -1.0])


class BoardError(ValueError):
    """An impossible board description (non-positive sizes, marker larger than its square)."""


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined ArUco dictionary called ``name`` (e.g. ``"DICT_4X4_50"``)."""
    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        raise BoardError(f"unknown ArUco dictionary {name!r}")
    return cv2.aruco.getPredefinedDictionary(code)


def marker_bits(dictionary: str, marker_id: int) -> np.ndarray:
    """The marker's cells including its black border, (n+2, n+2) bool, True = white.

    Row 0 is the marker's top edge, running from corner 0 to corner 1 (ArUco order).
    """
    d = aruco_dictionary(dictionary)
    n_ids = d.bytesList.shape[0]
    if not 0 <= marker_id < n_ids:
        raise BoardError(f"marker id {marker_id} not in {dictionary} (0..{n_ids - 1})")
    cells = d.markerSize + 2
    return d.generateImageMarker(marker_id, cells, borderBits=1) > 127


@dataclass(frozen=True)
class ChessboardSpec:
    """A chessboard with ``cols`` × ``rows`` inner corners of pitch ``square_m`` [m]."""

    cols: int
    rows: int
    square_m: float

    def __post_init__(self) -> None:
        if self.cols < 2 or self.rows < 2:
            raise BoardError(
                f"chessboard needs at least 2x2 inner corners, got {self.cols}x{self.rows}"
            )
        if not self.square_m > 0:
            raise BoardError(f"square size must be positive, got {self.square_m}")

    @property
    def name(self) -> str:
        return f"chessboard {self.cols}x{self.rows} square {self.square_m:g} m"

    def object_points(self) -> np.ndarray:
        """Inner corners (cols·rows, 3) [m], x fastest — findChessboardCorners' order."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.square_m
        return pts.astype(np.float64)

    def black_squares(self) -> list[np.ndarray]:
        """Corners (4, 3) of each black square in the board frame, outer squares included."""
        squares = []
        s = self.square_m
        for r in range(self.rows + 1):
            for c in range(self.cols + 1):
                if (r + c) % 2 == 0:  # the outer square at the origin is black
                    x0, y0 = (c - 1) * s, (r - 1) * s
                    squares.append(_rect(x0, y0, x0 + s, y0 + s))
        return squares

    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the printed squares in the board frame [m]."""
        s = self.square_m
        return (-s, -s, self.cols * s, self.rows * s)


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board: ``squares_x`` × ``squares_y`` squares, markers of ``marker_m``."""

    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise BoardError(
                f"ChArUco board needs at least 2x2 squares, got {self.squares_x}x{self.squares_y}"
            )
        if not 0 < self.marker_m < self.square_m:
            raise BoardError(
                f"marker size must be positive and smaller than the square "
                f"({self.marker_m} vs {self.square_m})"
            )
        d = aruco_dictionary(self.dictionary)
        n_markers = (self.squares_x * self.squares_y) // 2
        if n_markers > d.bytesList.shape[0]:
            raise BoardError(f"{self.dictionary} has too few markers for this board")

    @property
    def name(self) -> str:
        return (
            f"charuco {self.squares_x}x{self.squares_y} square {self.square_m:g} m "
            f"marker {self.marker_m:g} m {self.dictionary}"
        )

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y),
            self.square_m,
            self.marker_m,
            aruco_dictionary(self.dictionary),
        )

    def object_points(self) -> np.ndarray:
        """ChArUco (inner) corners (N, 3) [m] indexed by corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64)

    def markers(self) -> list[tuple[int, np.ndarray]]:
        """(marker id, corners (4, 3) in ArUco order) for every marker on the board."""
        board = self.cv_board()
        ids = board.getIds().ravel()
        return [
            (int(i), np.asarray(c, dtype=np.float64).reshape(4, 3))
            for i, c in zip(ids, board.getObjPoints(), strict=True)
        ]

    def black_squares(self) -> list[np.ndarray]:
        """Corners (4, 3) of each black square: every square that holds no marker."""
        s = self.square_m
        with_marker = set()
        for _, corners in self.markers():
            centre = corners.mean(axis=0)
            with_marker.add((int(centre[0] // s), int(centre[1] // s)))
        return [
            _rect(c * s, r * s, (c + 1) * s, (r + 1) * s)
            for r in range(self.squares_y)
            for c in range(self.squares_x)
            if (c, r) not in with_marker
        ]

    def extent_m(self) -> tuple[float, float, float, float]:
        return (0.0, 0.0, self.squares_x * self.square_m, self.squares_y * self.square_m)


BoardSpec = ChessboardSpec | CharucoSpec


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


@dataclass(frozen=True)
class BoardDetection:
    """Corners of one board found in one image, matched to their board-frame points.

    ``ids`` are the corner indices into the board's :meth:`object_points`.
    """

    image_points_px: np.ndarray  # (N, 2)
    object_points_m: np.ndarray  # (N, 3)
    ids: np.ndarray  # (N,)


# cornerSubPix half-window [px]: at most this, and at most this fraction of the corner spacing
# so that the window stays well inside the four squares that meet at the corner. Measured
# on rendered views (tests/test_calibration_uncertainty.py, tests/test_vision_calibrated.py):
# 5 px / 0.4 was honest too (intrinsics' χ² mean 8.8 of 9) but noisier (marker position
# error 0.59 / 0.35 / 0.36 mm mean in the three calibrated set-ups, against 0.37 / 0.21 /
# 0.19 here); 12 px / a third was worse (χ² 11.3, floor error 2.5 mm against 1.4)
_SUBPIX_HALF_WINDOW_PX = 10
_SUBPIX_WINDOW_FRACTION = 0.25


def _refine_saddles(grey: np.ndarray, corners: np.ndarray, board: ChessboardSpec) -> np.ndarray:
    """findChessboardCornersSB's corners moved to the saddle points by cv2.cornerSubPix.

    SB's own sub-pixel estimate (CALIB_CB_ACCURACY) is biased by the board's pose in a way
    that does not average out over views: on rendered views with exact truth it moved the
    calibrated cx by −0.52 px (t = −6 over 30 calibrations, each with poses of its own)
    and fx, fy by +0.4 px, so the intrinsics' error was 2.3× (variance) what their
    covariance said. cornerSubPix's gradient-orthogonality fit is unbiased at a symmetric
    saddle; after it the same calibrations' errors match their covariance (χ² mean 8.4,
    dof 9; benchmarks/bench_calibration.py).
    """
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
        float(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
    )
    half = int(min(_SUBPIX_HALF_WINDOW_PX, _SUBPIX_WINDOW_FRACTION * spacing))
    if half < 2:  # squares of a few pixels: no window fits, keep SB's estimate
        return corners.astype(np.float64)
    refined = cv2.cornerSubPix(
        grey,
        np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2),
        (half, half),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5),
    )
    return refined.reshape(-1, 2).astype(np.float64)


def detect_board(
    image: np.ndarray, board: BoardSpec, min_corners: int = 6
) -> BoardDetection | None:
    """Find ``board`` in a BGR or grey image, to sub-pixel precision; None if not found.

    Chessboards are found whole or not at all; ChArUco boards may be partly visible, and
    are accepted with at least ``min_corners`` corners.
    """
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if isinstance(board, ChessboardSpec):
        found, corners = cv2.findChessboardCornersSB(
            grey, (board.cols, board.rows), flags=cv2.CALIB_CB_ACCURACY
        )
        if not found:
            return None
        pts = _refine_saddles(grey, corners.reshape(-1, 2), board)
        ids = np.arange(len(pts))
        return BoardDetection(pts, board.object_points(), ids)
    detector = cv2.aruco.CharucoDetector(board.cv_board())
    ch_corners, ch_ids, _, _ = detector.detectBoard(grey)
    if ch_ids is None or len(ch_ids) < min_corners:
        return None
    ids = ch_ids.ravel().astype(int)
    obj = board.object_points()[ids]
    return BoardDetection(ch_corners.reshape(-1, 2).astype(np.float64), obj, ids)
