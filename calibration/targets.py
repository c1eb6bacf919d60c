"""Printable targets at true scale: the robot's marker (with its quiet zone) and the
calibration boards, as filled polygons in millimetres on a page (x right, y down).

Pure geometry; app/commands/print_target.py writes it as SVG or PNG.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmrtrack.calibration.boards import BoardSpec, CharucoSpec, ChessboardSpec, marker_bits
from wmrtrack.calibration.marker_spec import MarkerSpec

PAGE_MARGIN_MM = 15.0  # white around the target, room for the label
LABEL_MM = 12.0  # below the target: the sizes and ids, and a 100 mm scale bar
SCALE_BAR_MM = 100.0


@dataclass(frozen=True)
class Target:
    polygons: list[np.ndarray]  # black shapes, each (M, 2) [mm] on the page
    width_mm: float
    height_mm: float
    label: str
    cut_box_mm: tuple[float, float, float, float] | None = None  # quiet-zone outline


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _marker_cells(dictionary: str, marker_id: int, x0: float, y0: float, side: float):
    """Black cells of a marker whose black square spans [x0, x0+side]² (rows merged)."""
    bits = marker_bits(dictionary, marker_id)
    n = bits.shape[0]
    cell = side / n
    out = []
    for r in range(n):
        c = 0
        while c < n:
            if not bits[r, c]:
                start = c
                while c < n and not bits[r, c]:
                    c += 1
                out.append(
                    _rect(x0 + start * cell, y0 + r * cell, x0 + c * cell, y0 + (r + 1) * cell)
                )
            else:
                c += 1
    return out


def board_target(board: BoardSpec) -> Target:
    """The board's black squares (and ChArUco markers), one white square of margin."""
    x0, y0, x1, y1 = (1e3 * v for v in board.extent_m())
    s = 1e3 * board.square_m
    ox, oy = PAGE_MARGIN_MM + s - x0, PAGE_MARGIN_MM + s - y0  # board frame → page
    polys = [sq[:, :2] * 1e3 + (ox, oy) for sq in board.black_squares()]
    if isinstance(board, CharucoSpec):
        for marker_id, corners in board.markers():
            tl = corners[:, :2].min(axis=0) * 1e3 + (ox, oy)
            polys += _marker_cells(board.dictionary, marker_id, tl[0], tl[1], 1e3 * board.marker_m)
    w = (x1 - x0) + 2 * s + 2 * PAGE_MARGIN_MM
    h = (y1 - y0) + 2 * s + 2 * PAGE_MARGIN_MM + LABEL_MM
    if isinstance(board, ChessboardSpec):
        label = f"chessboard: {board.cols} x {board.rows} inner corners, square {s:g} mm"
    else:
        label = (
            f"ChArUco: {board.squares_x} x {board.squares_y} squares, square {s:g} mm, "
            f"marker {1e3 * board.marker_m:g} mm, {board.dictionary}"
        )
    return Target(polys, w, h, label)


def marker_target(spec: MarkerSpec) -> Target:
    """The robot's marker, its quiet zone (one cell of white) outlined for cutting."""
    side = 1e3 * spec.size_m
    n = marker_bits(spec.dictionary, spec.marker_id).shape[0]
    quiet = side / n
    x0 = y0 = PAGE_MARGIN_MM + quiet
    polys = _marker_cells(spec.dictionary, spec.marker_id, x0, y0, side)
    w = side + 2 * quiet + 2 * PAGE_MARGIN_MM
    h = w + LABEL_MM
    label = f"marker: {spec.dictionary} id {spec.marker_id}, black square {side:g} mm"
    cut = (x0 - quiet, y0 - quiet, x0 + side + quiet, y0 + side + quiet)
    return Target(polys, max(w, 2 * PAGE_MARGIN_MM + SCALE_BAR_MM), h, label, cut)
