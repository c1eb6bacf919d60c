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

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel

_PROFILE_STEP_PX = 0.25  # [px] sample spacing across an edge
_EDGE_FRACTIONS = (0.14, 0.86)  # part of each edge used: away from the corners' junctions
_MIN_POINTS_PER_EDGE = 5


def _edge_points_px(
    gray: np.ndarray, corners_px: np.ndarray, half_width_px: float
) -> list[np.ndarray]:
    """Sub-pixel points on each of the 4 outer edges, in distorted pixels.

    The marker is dark inside and light outside, so along the outward normal the
    intensity rises: the edge is where that rise is steepest.
    """
    centre = corners_px.mean(axis=0)
    side_px = float(np.mean(np.linalg.norm(corners_px - np.roll(corners_px, -1, axis=0), axis=1)))
    n_along = max(
        _MIN_POINTS_PER_EDGE + 2, int(side_px * (_EDGE_FRACTIONS[1] - _EDGE_FRACTIONS[0]))
    )
    fractions = np.linspace(_EDGE_FRACTIONS[0], _EDGE_FRACTIONS[1], n_along)
    offsets = np.arange(-half_width_px, half_width_px + 1e-9, _PROFILE_STEP_PX)
    maps = []
    normals = []
    bases = []
    for i in range(4):
        a, b = corners_px[i], corners_px[(i + 1) % 4]
        t = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        n = np.array([t[1], -t[0]])
        if np.dot(n, (a + b) / 2.0 - centre) < 0.0:
            n = -n
        base = a + fractions[:, None] * (b - a)  # (M, 2)
        maps.append(base[:, None, :] + offsets[None, :, None] * n)  # (M, K, 2)
        normals.append(n)
        bases.append(base)
    grid = np.concatenate(maps, axis=0)  # (4M, K, 2)
    # sample a float copy of just the marker's neighbourhood: remap on uint8 would round
    # every profile value to an integer grey level
    h, w = gray.shape[:2]
    x0 = int(np.clip(np.floor(grid[..., 0].min()) - 2, 0, w - 1))
    y0 = int(np.clip(np.floor(grid[..., 1].min()) - 2, 0, h - 1))
    x1 = int(np.clip(np.ceil(grid[..., 0].max()) + 3, x0 + 1, w))
    y1 = int(np.clip(np.ceil(grid[..., 1].max()) + 3, y0 + 1, h))
    patch = gray[y0:y1, x0:x1].astype(np.float32)
    grid = (grid - np.array([x0, y0])).astype(np.float32)
    prof = cv2.remap(
        patch,
        grid[..., 0],
        grid[..., 1],
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    # Edge position by the area (first-moment) rule: the ideal step with the same
    # integral as the profile. Pixel sampling preserves area, so unlike a gradient peak
    # this has no bias depending on where the edge falls within a pixel (axis-aligned
    # edges put every sample at the same phase, so such a bias would not average out).
    m = len(fractions)
    n_end = max(2, round(0.5 / _PROFILE_STEP_PX))
    pos = np.empty(len(prof))
    good = np.empty(len(prof), dtype=bool)
    span = offsets[-1] - offsets[0]
    for i in range(4):
        p = prof[i * m : (i + 1) * m]
        dark = float(np.median(p[:, :n_end]))
        light = float(np.median(p[:, -n_end:]))
        contrast = light - dark
        if contrast < 10.0:
            good[i * m : (i + 1) * m] = False
            pos[i * m : (i + 1) * m] = 0.0
            continue
        frac = np.clip((p - dark) / contrast, -0.25, 1.25)
        area = _PROFILE_STEP_PX * (frac.sum(axis=1) - 0.5 * (frac[:, 0] + frac[:, -1]))
        pos[i * m : (i + 1) * m] = offsets[-1] - area
        # a profile whose ends are not at the edge's two levels straddles something else
        ends_ok = (np.abs(p[:, 0] - dark) < 0.35 * contrast) & (
            np.abs(p[:, -1] - light) < 0.35 * contrast
        )
        good[i * m : (i + 1) * m] = ends_ok & (np.abs(pos[i * m : (i + 1) * m]) < 0.45 * span)
    out = []
    for i in range(4):
        sl = slice(i * m, (i + 1) * m)
        pts = bases[i] + pos[sl, None] * normals[i]
        out.append(pts[good[sl]])
    return out


def _fit_line(points: np.ndarray) -> np.ndarray | None:
    """Total-least-squares line (a, b, c), a x + b y + c = 0 with a² + b² = 1.

    One pass of outlier rejection (3.5 robust sigmas) keeps a speck of dirt or a shadow
    crossing the edge from tilting the line.
    """
    pts = points
    for _ in range(2):
        if len(pts) < _MIN_POINTS_PER_EDGE:
            return None
        mean = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
        normal = vt[1]
        line = np.array([normal[0], normal[1], -float(normal @ mean)])
        resid = pts @ line[:2] + line[2]
        mad = float(np.median(np.abs(resid - np.median(resid))))
        keep = np.abs(resid) <= max(3.5 * 1.4826 * mad, 1e-12)
        if keep.all():
            return line
        pts = pts[keep]
    return line


def refine_corners_normalised(
    gray: np.ndarray,
    corners_px: np.ndarray,
    camera: CameraModel,
    cells_per_side: int,
) -> np.ndarray | None:
    """Refined marker corners in ideal normalised camera coordinates, (4, 2).

    Parameters
    ----------
    gray
        Single-channel image (uint8 or float32).
    corners_px
        The detector's 4 corners (distorted pixels), in ArUco order.
    camera
        The lens model used to undistort the edge points.
    cells_per_side
        Marker bits plus the two border cells: the profile across an edge spans under half
        a cell so the next (inner) edge of the black border never enters it.

    Returns
    -------
    The corners, or None if an edge could not be measured (the caller falls back).
    """
    corners_px = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    side_px = float(np.mean(np.linalg.norm(corners_px - np.roll(corners_px, -1, axis=0), axis=1)))
    cell_px = side_px / cells_per_side
    half_width_px = float(np.clip(0.6 * cell_px, 1.5, 6.0))
    out = corners_px
    result = None
    # the second pass centres every profile on the first pass's edges
    for _ in range(2):
        result = _lines_to_corners(gray, out, camera, half_width_px)
        if result is None:
            return None
        out = camera.distort_normalised(result)
    return result


def _lines_to_corners(
    gray: np.ndarray, corners_px: np.ndarray, camera: CameraModel, half_width_px: float
) -> np.ndarray | None:
    edges = _edge_points_px(gray, corners_px, half_width_px)
    lines = []
    for pts in edges:
        if len(pts) < _MIN_POINTS_PER_EDGE:
            return None
        norm = camera.undistort_pixels(pts)
        norm = norm[np.all(np.isfinite(norm), axis=1)]
        line = _fit_line(norm)
        if line is None:
            return None
        lines.append(line)
    out = np.empty((4, 2))
    # corner i is where edge i-1 (ending at it) meets edge i (starting at it)
    for i in range(4):
        p = np.cross(lines[i - 1], lines[i])
        if abs(p[2]) < 1e-15:
            return None
        out[i] = p[:2] / p[2]
    if not np.all(np.isfinite(out)):
        return None
    return out
