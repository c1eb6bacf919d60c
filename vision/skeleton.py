"""Thinning of a binary mask to a one-pixel skeleton, and the skeleton's topology.

Zhang & Suen, "A fast parallel algorithm for thinning digital patterns", CACM 27(3), 1984.
Each sub-iteration codes every pixel's 8 neighbours into one byte with a single
``cv2.filter2D`` and looks the deletion rule up in a 256-entry table, so a pass costs two
image-wide OpenCV calls (cv2.ximgproc, which has a thinning, is not in the headless wheel).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# neighbour weights: P2 (N) = 1, P3 (NE) = 2, P4 (E) = 4, ... P9 (NW) = 128, clockwise
_CODE_KERNEL = np.array([[128, 1, 2], [64, 0, 4], [32, 16, 8]], dtype=np.float32)
_COUNT_KERNEL = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=np.float32)
_MAX_PASSES = 200


def _ring(code: int) -> list[int]:
    """P2..P9 as 0/1 from a neighbour code."""
    return [(code >> k) & 1 for k in range(8)]


def _transitions(ring: list[int]) -> int:
    """0 → 1 transitions going once round the ring (Zhang–Suen's A, the crossing number)."""
    return sum(1 for k in range(8) if ring[k] == 0 and ring[(k + 1) % 8] == 1)


def _build_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    first = np.zeros(256, dtype=np.uint8)
    second = np.zeros(256, dtype=np.uint8)
    crossing = np.zeros(256, dtype=np.uint8)
    for code in range(256):
        p = _ring(code)
        p2, _, p4, _, p6, _, p8, _ = p
        b = sum(p)
        a = _transitions(p)
        crossing[code] = a
        if 2 <= b <= 6 and a == 1:
            if p2 * p4 * p6 == 0 and p4 * p6 * p8 == 0:
                first[code] = 1
            if p2 * p4 * p8 == 0 and p2 * p6 * p8 == 0:
                second[code] = 1
    return first, second, crossing


_FIRST, _SECOND, _CROSSING = _build_tables()


def neighbour_codes(mask01: np.ndarray) -> np.ndarray:
    """Per-pixel byte of the 8 neighbours of a 0/1 uint8 mask (zero outside the image)."""
    return cv2.filter2D(mask01, cv2.CV_8U, _CODE_KERNEL, borderType=cv2.BORDER_CONSTANT, delta=0)


def thin(mask: np.ndarray) -> np.ndarray:
    """Zhang–Suen skeleton of a binary mask (nonzero = foreground), as a 0/1 uint8 image."""
    img = (np.asarray(mask) > 0).astype(np.uint8)
    for _ in range(_MAX_PASSES):
        changed = False
        for table in (_FIRST, _SECOND):
            delete = cv2.LUT(neighbour_codes(img), table) & img
            if cv2.countNonZero(delete):
                img &= 1 - delete
                changed = True
        if not changed:
            break
    return img


def crossing_numbers(skeleton01: np.ndarray) -> np.ndarray:
    """Crossing number of every skeleton pixel (1: end, 2: line, ≥ 3: junction), 0 off it."""
    return cv2.LUT(neighbour_codes(skeleton01), _CROSSING) * skeleton01


@dataclass(frozen=True)
class Branch:
    """One junction-free piece of a skeleton.

    ``route_xy`` (n, 2) pixel (x, y) from one end to the other; ``pixels_xy`` (m, 2) every
    pixel of the branch (m ≥ n: staircase corners are not on the route); ``closed`` whether
    it is a loop.
    """

    route_xy: np.ndarray
    pixels_xy: np.ndarray
    closed: bool


def order_branches(branches01: np.ndarray) -> list[Branch]:
    """Every 8-connected branch of a junction-free 0/1 skeleton, ordered end to end.

    A one-pixel-wide open curve's outer border, as ``cv2.findContours`` traces it, runs
    from one end pixel along one side to the other end and back along the other side; the
    stretch from the end first in raster order to the next end is the branch in order,
    found without any Python per pixel. A branch without an end pixel (one with at most one
    8-neighbour) that has more than 8 pixels is a closed loop.
    """
    contours, _ = cv2.findContours(branches01, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return []
    w = branches01.shape[1]
    # 8-neighbour count of every pixel (the centre weight removes the pixel itself)
    count = cv2.filter2D(branches01, cv2.CV_8U, _COUNT_KERNEL, borderType=cv2.BORDER_CONSTANT)
    out = []
    for c in contours:
        xy = c.reshape(-1, 2)
        raster = xy[:, 1] * w + xy[:, 0]
        pixels_raster, first_seen = np.unique(raster, return_index=True)
        pixels_xy = xy[first_seen]
        ends = np.nonzero(count[xy[:, 1], xy[:, 0]] <= 1)[0]
        if len(ends) == 0:
            out.append(Branch(xy.astype(np.float64), pixels_xy, len(pixels_raster) > 8))
            continue
        start = int(ends[np.argmin(raster[ends])])
        rolled = np.roll(xy, -start, axis=0)
        later = (ends - start) % len(xy)
        later = later[later > 0]
        stop = int(later.min()) if len(later) else len(xy) // 2
        out.append(Branch(rolled[: stop + 1].astype(np.float64), pixels_xy, False))
    # the order of the branches' first pixels in raster order, as connected components
    firsts = [int(np.min(b.pixels_xy[:, 1] * w + b.pixels_xy[:, 0])) for b in out]
    return [out[k] for k in np.argsort(firsts, kind="stable")]
