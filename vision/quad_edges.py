"""Sub-pixel corners of a dark square marker from its four straight outer edges.

ArUco's own refinement (``cornerSubPix``) looks for a saddle point; a marker's outer corner
is an L-junction, and on a marker a few dozen pixels wide that costs a tenth of a pixel or
more, enough for millimetres on the floor. Here each outer edge is measured at many points
along its length (the gradient peak of a short intensity profile across it, interpolated to
a fraction of a pixel), the points are undistorted, a straight line is fitted to each edge
in ideal normalised coordinates (where the image of a straight edge is exactly straight)
and neighbouring lines are intersected. A symmetric blur moves no edge, so the corners come
out unbiased under defocus.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel

_PROFILE_STEP_PX = 0.25  # [px] sample spacing across an edge
_EDGE_FRACTIONS = (0.14, 0.86)  # part of each edge used: away from the corners' junctions
_MIN_POINTS_PER_EDGE = 5
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-14)
# edge i runs from corner i to corner i + 1; a fancy index is a tenth of np.roll's cost
_NEXT = np.array([1, 2, 3, 0])
_PREVIOUS = np.array([3, 0, 1, 2])
_TURN_RIGHT = np.array([1.0, -1.0])  # (tx, ty)[::-1] * this = (ty, -tx)


def _mean_side_px(corners_px: np.ndarray) -> float:
    """Mean side length of the quadrilateral (4, 2), as np.mean(np.linalg.norm(...)) gives."""
    edge = corners_px[_NEXT] - corners_px
    return float(np.sqrt(np.sum(edge * edge, axis=1)).sum()) / 4.0


@lru_cache(maxsize=64)
def _fractions(n_along: int) -> np.ndarray:
    """Where along an edge its profiles sit. The same few counts come back frame after
    frame, and a call of np.linspace costs more than the rest of a profile's geometry."""
    out = np.linspace(_EDGE_FRACTIONS[0], _EDGE_FRACTIONS[1], n_along)
    out.setflags(write=False)
    return out


def _row_medians_all(values: np.ndarray) -> np.ndarray:
    """Median of each row (R, N), what np.median(axis=1) gives at a tenth of its cost."""
    ordered = np.sort(values, axis=1)
    n = values.shape[1]
    return 0.5 * (ordered[:, (n - 1) // 2] + ordered[:, n // 2])


def _edge_points_px(
    gray: np.ndarray, origin_px: tuple[int, int], corners_px: np.ndarray, half_width_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel points on each of the 4 outer edges, in distorted (whole-image) pixels.

    The marker is dark inside and light outside, so along the outward normal the
    intensity rises. Returns the points (4, M, 2) and which of them are usable (4, M).
    All four edges go through each step together: per-edge Python loops cost more than
    the arithmetic at these sizes.
    """
    nxt = corners_px[_NEXT]
    edge = nxt - corners_px
    length = np.sqrt(np.sum(edge * edge, axis=1))
    side_px = float(length.sum()) / 4.0
    n_along = max(
        _MIN_POINTS_PER_EDGE + 2, int(side_px * (_EDGE_FRACTIONS[1] - _EDGE_FRACTIONS[0]))
    )
    fractions = _fractions(n_along)
    offsets = np.arange(-half_width_px, half_width_px + 1e-9, _PROFILE_STEP_PX)
    normals = (edge / np.maximum(length, 1e-9)[:, None])[:, ::-1] * _TURN_RIGHT
    centre = corners_px.sum(axis=0) / 4.0
    outward = np.sum(normals * ((corners_px + nxt) / 2.0 - centre), axis=1)
    normals *= np.where(outward < 0.0, -1.0, 1.0)[:, None]
    bases = corners_px[:, None, :] + fractions[None, :, None] * edge[:, None, :]
    # the sample grid (4, M, K) as its x and y apart: remap wants them so, contiguous
    gx = bases[:, :, 0, None] + offsets * normals[:, 0, None, None]
    gy = bases[:, :, 1, None] + offsets * normals[:, 1, None, None]
    # sample a float copy of just the marker's neighbourhood: remap on uint8 would round
    # every profile value to an integer grey level
    h, w = gray.shape[:2]
    ox, oy = origin_px
    x0 = min(max(math.floor(gx.min()) - 2 - ox, 0), w - 1)
    y0 = min(max(math.floor(gy.min()) - 2 - oy, 0), h - 1)
    x1 = min(max(math.ceil(gx.max()) + 3 - ox, x0 + 1), w)
    y1 = min(max(math.ceil(gy.max()) + 3 - oy, y0 + 1), h)
    patch = gray[y0:y1, x0:x1].astype(np.float32)
    m, k = n_along, len(offsets)
    prof = cv2.remap(
        patch,
        (gx - (x0 + ox)).astype(np.float32).reshape(4 * m, k),
        (gy - (y0 + oy)).astype(np.float32).reshape(4 * m, k),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    prof = prof.reshape(4, m, k)
    # Edge position by the area (first-moment) rule: the ideal step with the same
    # integral as the profile. Pixel sampling preserves area, so unlike a gradient peak
    # this has no bias depending on where the edge falls within a pixel (axis-aligned
    # edges put every sample at the same phase, so such a bias would not average out).
    n_end = max(2, round(0.5 / _PROFILE_STEP_PX))
    # each edge's dark (inner) and light (outer) level, the eight medians in one sort
    ends = np.concatenate([prof[:, :, :n_end].reshape(4, -1), prof[:, :, -n_end:].reshape(4, -1)])
    levels = _row_medians_all(ends)
    dark, light = levels[:4, None], levels[4:, None]
    contrast = light - dark
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (prof - dark[..., None]) / contrast[..., None]
    np.minimum(np.maximum(frac, -0.25, out=frac), 1.25, out=frac)  # np.clip, less overhead
    area = _PROFILE_STEP_PX * (frac.sum(axis=2) - 0.5 * (frac[:, :, 0] + frac[:, :, -1]))
    pos = offsets[-1] - area
    span = offsets[-1] - offsets[0]
    # a profile whose ends are not at the edge's two levels straddles something else
    good = (
        (np.abs(prof[:, :, 0] - dark) < 0.35 * contrast)
        & (np.abs(prof[:, :, -1] - light) < 0.35 * contrast)
        & (np.abs(pos) < 0.45 * span)
        & (contrast >= 10.0)
    )
    points = bases + pos[..., None] * normals[:, None, :]
    return points, good


def _undistort(camera: CameraModel, px: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) → ideal normalised coordinates, as ``camera.undistort_pixels``.

    cv2.undistortPoints iterated to convergence is ~5x faster than the model's own Newton
    solver; every point is checked by distorting it back through the model, and those not
    within 1e-6 px (near a fold of a strong lens, say) are solved by the model instead.
    """
    xy = cv2.undistortPoints(
        px.reshape(-1, 1, 2),
        camera.camera_matrix,
        camera.dist_coeffs,
        None,
        None,
        None,
        _UNDISTORT_CRITERIA,
    ).reshape(-1, 2)
    back = camera.distort_normalised(xy)
    off = ~(np.abs(back - px) < 1e-6).all(axis=1)  # NaN counts as off
    if off.any():
        xy[off] = camera.undistort_pixels(px[off])
    return xy


def _row_medians(values: np.ndarray, ok: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median of each row's ``ok`` entries, (R, 1); np.nanmedian is ~10x slower here."""
    ordered = np.sort(np.where(ok, values, np.inf), axis=1)
    rows = np.arange(len(values))
    mid = 0.5 * (ordered[rows, (count - 1) // 2] + ordered[rows, count // 2])
    return mid[:, None]


def _fit_lines(points: np.ndarray, usable: np.ndarray) -> np.ndarray | None:
    """Total-least-squares lines (4, 3), a x + b y + c = 0 with a² + b² = 1, one per edge.

    ``points`` (4, M, 2), ``usable`` (4, M). One pass of outlier rejection (3.5 robust
    sigmas) keeps a speck of dirt or a shadow crossing the edge from tilting a line; an
    edge without outliers keeps its first fit, since the second sees the same points.
    """
    ok = usable
    lines = np.empty((4, 3))
    for _ in range(2):
        count = ok.sum(axis=1)
        if (count < _MIN_POINTS_PER_EDGE).any():
            return None
        weight = ok.astype(np.float64)
        mean = np.einsum("em,emk->ek", weight, points) / count[:, None]
        d = (points - mean[:, None, :]) * weight[..., None]
        sxx = np.einsum("em,em->e", d[..., 0], d[..., 0])
        syy = np.einsum("em,em->e", d[..., 1], d[..., 1])
        sxy = np.einsum("em,em->e", d[..., 0], d[..., 1])
        # the major axis of the scatter is the edge's direction; its normal is the line's
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        lines = np.empty((4, 3))
        normal = lines[:, :2]
        normal[:, 0] = -np.sin(theta)
        normal[:, 1] = np.cos(theta)
        lines[:, 2] = -np.sum(normal * mean, axis=1)
        resid = np.einsum("emk,ek->em", points, normal) + lines[:, 2:3]
        med = _row_medians(resid, ok, count)
        mad = _row_medians(np.abs(resid - med), ok, count)
        keep = ok & (np.abs(resid) <= np.maximum(3.5 * 1.4826 * mad, 1e-12))
        if (keep == ok).all():
            break
        ok = keep
    return lines


def refine_corners_normalised(
    gray: np.ndarray,
    corners_px: np.ndarray,
    camera: CameraModel,
    cells_per_side: int,
    origin_px: tuple[int, int] = (0, 0),
) -> np.ndarray | None:
    """Refined marker corners in ideal normalised camera coordinates, (4, 2).

    Parameters
    ----------
    gray
        Single-channel image (uint8 or float32): the whole frame, or a crop of it whose
        top-left pixel is ``origin_px`` and which holds the marker with a few pixels to
        spare (the result is then the same as on the whole frame).
    corners_px
        The detector's 4 corners (distorted whole-image pixels), in ArUco order.
    camera
        The lens model used to undistort the edge points.
    cells_per_side
        Marker bits plus the two border cells: the profile across an edge spans under half
        a cell so the next (inner) edge of the black border never enters it.
    origin_px
        (x, y) of ``gray``'s top-left pixel in the whole image.

    Returns
    -------
    The corners, or None if an edge could not be measured (the caller falls back).
    """
    corners_px = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    cell_px = _mean_side_px(corners_px) / cells_per_side
    half_width_px = min(max(0.6 * cell_px, 1.5), 6.0)
    first = _lines_to_corners(gray, origin_px, corners_px, camera, half_width_px)
    if first is None:
        return None
    # the second pass centres every profile on the first pass's edges
    return _lines_to_corners(
        gray, origin_px, camera.distort_normalised(first), camera, half_width_px
    )


def _lines_to_corners(
    gray: np.ndarray,
    origin_px: tuple[int, int],
    corners_px: np.ndarray,
    camera: CameraModel,
    half_width_px: float,
) -> np.ndarray | None:
    points_px, good = _edge_points_px(gray, origin_px, corners_px, half_width_px)
    if (good.sum(axis=1) < _MIN_POINTS_PER_EDGE).any():
        return None
    # one undistortion for all four edges: its Newton loop costs per call, not per point
    norm = np.zeros(points_px.shape)
    norm[good] = _undistort(camera, points_px[good])
    finite = np.isfinite(norm).all(axis=2)
    if not finite.all():
        good = good & finite
        norm[~finite] = 0.0
    lines = _fit_lines(norm, good)
    if lines is None:
        return None
    # corner i is where edge i-1 (ending at it) meets edge i (starting at it): the cross
    # product of the two lines in homogeneous coordinates
    a, b = lines[_PREVIOUS], lines
    p = np.column_stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ]
    )
    if (np.abs(p[:, 2]) < 1e-15).any():
        return None
    out = p[:, :2] / p[:, 2:3]
    if not np.all(np.isfinite(out)):
        return None
    return out
