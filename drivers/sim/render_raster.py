"""Exact polygon rasterisation through a distorting camera, anti-aliased by supersampling.

A planar polygon in the floor frame is clipped against the camera's near plane and against
a rectangle of ideal (undistorted) normalised coordinates inside which the lens model is
one-to-one, its edges are subdivided finely in ideal coordinates (where straight 3-D edges
stay straight), and the vertices go through the camera model's own distortion. The
outline is filled at ``supersample``× resolution and block-averaged, so every pixel gets
its area coverage to 1/supersample² and edges land where the model puts them (measured
bias ≈ 0.01 px, see tests/test_renderer.py).

cv2.fillPoly fills the pixels *on* the outline as well as inside it, which grows shapes by
about half a fine pixel; outlines are inset by that much to compensate.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel

_SHIFT = 8  # fixed-point fraction bits for cv2.fillPoly
_INSET_FINE_PX = 0.45  # measured: makes fillPoly's coverage unbiased (edge offset ≈ 0)

Colour = tuple[int, int, int]


def _next(a: np.ndarray) -> np.ndarray:
    """Each vertex's successor round a closed polygon (np.roll(a, -1, 0), a tenth the cost)."""
    return np.concatenate((a[1:], a[:1]))


def _prev(a: np.ndarray) -> np.ndarray:
    """Each vertex's predecessor round a closed polygon (np.roll(a, 1, 0))."""
    return np.concatenate((a[-1:], a[:-1]))


def clip_half_plane(poly: np.ndarray, signed: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman against ``signed >= 0``, vectorised over the vertices."""
    inside = signed >= 0.0
    if inside.all():
        return poly
    if not inside.any():
        return poly[:0]
    nxt_poly = _next(poly)
    nxt_signed = _next(signed)
    cross = inside != _next(inside)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, signed / (signed - nxt_signed), 0.0)
    x = poly + t[:, None] * (nxt_poly - poly)
    stacked = np.stack([poly, x], axis=1)  # per edge: start vertex, crossing point
    keep = np.stack([inside, cross], axis=1)
    return stacked[keep]


def _fold_radius(d8: np.ndarray) -> float:
    """Smallest ideal radius where r·radial(r) stops increasing (the lens model folds)."""
    r = np.linspace(0.0, 4.0, 8001)
    r2 = r * r
    k1, k2, _, _, k3, k4, k5, k6 = d8
    rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    bad = np.nonzero(np.diff(rd) <= 0.0)[0]
    return float(r[bad[0]]) if bad.size else float(r[-1])


class Rasteriser:
    """Projects and fills floor-frame polygons for one camera.

    Parameters
    ----------
    camera
        The camera model; its distortion is applied exactly.
    supersample
        Fine pixels per image pixel along each axis.
    near_m
        Near clipping plane distance [m].
    edge_step_px
        Longest edge piece after subdivision, in image pixels.
    """

    def __init__(
        self,
        camera: CameraModel,
        supersample: int = 4,
        near_m: float = 0.01,
        edge_step_px: float = 2.0,
    ) -> None:
        self.camera = camera
        self.supersample = int(supersample)
        self.near_m = near_m
        self._step = edge_step_px / min(camera.fx, camera.fy)
        w, h = camera.image_size
        border = np.concatenate(
            [
                np.column_stack([np.linspace(-0.5, w - 0.5, 200), np.full(200, -0.5)]),
                np.column_stack([np.linspace(-0.5, w - 0.5, 200), np.full(200, h - 0.5)]),
                np.column_stack([np.full(200, -0.5), np.linspace(-0.5, h - 0.5, 200)]),
                np.column_stack([np.full(200, w - 0.5), np.linspace(-0.5, h - 0.5, 200)]),
            ]
        )
        ideal = camera.undistort_pixels(border)
        if np.isnan(ideal).any():
            raise ValueError("the lens model folds inside the image; it cannot be rendered")
        lo = ideal.min(axis=0)
        hi = ideal.max(axis=0)
        margin = 0.03 * (hi - lo)
        lo, hi = lo - margin, hi + margin
        # keep the clip rectangle inside the region where the lens model is one-to-one
        r_fold = 0.98 * _fold_radius(camera._dist8)
        corner_r = float(np.hypot(np.maximum(-lo, hi)[0], np.maximum(-lo, hi)[1]))
        if corner_r > r_fold:
            shrink = r_fold / corner_r
            lo = np.minimum(lo * shrink, ideal.min(axis=0))
            hi = np.maximum(hi * shrink, ideal.max(axis=0))
        self._lo = lo
        self._hi = hi

    # ---------------------------------------------------------------- geometry
    def outline_px(self, points_floor_m: np.ndarray) -> np.ndarray | None:
        """Distorted-pixel outline (K, 2) of a planar polygon (M, 3), or None if invisible."""
        cam = self.camera
        pts = np.asarray(points_floor_m, dtype=np.float64) @ cam.rotation.T + cam.tvec
        pts = clip_half_plane(pts, pts[:, 2] - self.near_m)
        if len(pts) < 3:
            return None
        xy = pts[:, :2] / pts[:, 2:3]
        lo, hi = self._lo, self._hi
        if (xy < lo).any() or (xy > hi).any():
            for axis in (0, 1):
                xy = clip_half_plane(xy, xy[:, axis] - lo[axis])
                if len(xy) < 3:
                    return None
                xy = clip_half_plane(xy, hi[axis] - xy[:, axis])
                if len(xy) < 3:
                    return None
        xy = self._subdivide(xy)
        return cam.distort_normalised(xy)

    def outlines_px(self, polygons: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        """:meth:`outline_px` of many polygons (each (M_i, 3)), the same numbers, batched.

        A frame's robot is ~100 small polygons (more with motion blur) and the per-call
        overhead of a dozen numpy operations was most of its cost: the polygons that need
        no clipping, nearly all of them, are transformed, subdivided and distorted in one
        go; the rest take the one-by-one path.
        """
        if not polygons:
            return []
        cam = self.camera
        sizes = np.array([len(p) for p in polygons])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        pts = np.concatenate([np.asarray(p, dtype=np.float64) for p in polygons])
        pts = pts @ cam.rotation.T + cam.tvec
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pts[:, :2] / pts[:, 2:3]
        lo, hi = self._lo, self._hi
        ok = (pts[:, 2] >= self.near_m) & np.all((xy >= lo) & (xy <= hi), axis=1)
        simple = np.logical_and.reduceat(ok, starts) & (sizes >= 3)
        out: list[np.ndarray | None] = [None] * len(polygons)
        for i in np.nonzero(~simple)[0]:
            out[i] = self.outline_px(polygons[i])
        if not simple.any():
            return out
        idx = np.nonzero(simple)[0]
        take = np.repeat(simple, sizes)
        xy = xy[take]
        sub_sizes = sizes[idx]
        nxt = xy[_next_index(sub_sizes)]
        n = np.maximum(1, np.ceil(np.linalg.norm(nxt - xy, axis=1) / self._step)).astype(int)
        start = np.repeat(xy, n, axis=0)
        delta = np.repeat((nxt - xy) / n[:, None], n, axis=0)
        frac = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        px = cam.distort_normalised(start + frac[:, None] * delta)
        per_poly = np.add.reduceat(n, np.concatenate([[0], np.cumsum(sub_sizes)[:-1]]))
        for i, piece in zip(idx, split_rows(px, per_poly), strict=True):
            out[i] = piece
        return out

    def _subdivide(self, xy: np.ndarray) -> np.ndarray:
        nxt = _next(xy)
        n = np.maximum(1, np.ceil(np.linalg.norm(nxt - xy, axis=1) / self._step)).astype(int)
        if (n == 1).all():
            return xy
        start = np.repeat(xy, n, axis=0)
        delta = np.repeat((nxt - xy) / n[:, None], n, axis=0)
        frac = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        return start + frac[:, None] * delta

    # ---------------------------------------------------------------- filling
    def fine_outline(
        self,
        outline_px: np.ndarray,
        origin_px: tuple[float, float],
        supersample: int | None = None,
    ) -> np.ndarray:
        """Fixed-point fine-grid outline for cv2.fillPoly(shift=_SHIFT), inset for its bias.

        ``origin_px`` is the image point of the fine grid's corner; a fractional origin
        shifts the grid's samples by that much. ``supersample`` overrides the rasteriser's.
        """
        ss = supersample or self.supersample
        fine = (outline_px - np.asarray(origin_px, dtype=np.float64) + 0.5) * ss - 0.5
        fine = _inset(fine, _INSET_FINE_PX)
        return np.round(fine * (1 << _SHIFT)).astype(np.int32)

    def fine_outlines(
        self,
        outlines_px: Sequence[np.ndarray],
        origin_px: tuple[float, float],
        supersample: int | None = None,
    ) -> list[np.ndarray]:
        """:meth:`fine_outline` of many outlines, the same numbers, batched."""
        if not outlines_px:
            return []
        sizes = np.array([len(o) for o in outlines_px])
        ss = supersample or self.supersample
        fine = (np.concatenate(outlines_px) - np.asarray(origin_px, dtype=np.float64) + 0.5) * ss
        fine -= 0.5
        inset = _inset_many(fine, sizes, _INSET_FINE_PX)
        if inset is None:  # a polygon with a repeated vertex: the one-by-one path drops it
            return [self.fine_outline(o, origin_px, ss) for o in outlines_px]
        fixed = np.round(inset * (1 << _SHIFT)).astype(np.int32)
        return split_rows(fixed, sizes)

    def draw(
        self,
        image: np.ndarray,
        polygons: Sequence[tuple[np.ndarray, Colour]],
        pad_px: int = 1,
    ) -> tuple[int, int, int, int] | None:
        """Paint floor-frame polygons, in order, into ``image`` (BGR uint8, in place).

        Returns the touched region (x0, y0, x1, y1) or None if nothing was visible.
        """
        outlines = []
        for pts, colour in polygons:
            px = self.outline_px(pts)
            if px is not None:
                outlines.append((px, colour))
        roi = self.bounds(o for o, _ in outlines)
        if roi is None:
            return None
        x0, y0, x1, y1 = _pad(roi, pad_px, image.shape)
        if x1 <= x0 or y1 <= y0:
            return None
        ss = self.supersample
        fine = upsample(image[y0:y1, x0:x1], ss)
        for px, colour in outlines:
            cv2.fillPoly(fine, [self.fine_outline(px, (x0, y0))], colour, cv2.LINE_8, _SHIFT)
        image[y0:y1, x0:x1] = cv2.resize(fine, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        return x0, y0, x1, y1

    def coverage(self, outlines: Sequence[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
        """Union coverage in [0, 1] (float32, ``shape`` = (h, w)) of pixel outlines."""
        ss = self.supersample
        h, w = shape
        fine = np.zeros((h * ss, w * ss), np.uint8)
        for pts in self.fine_outlines(list(outlines), (0, 0)):
            cv2.fillPoly(fine, [pts], 255, cv2.LINE_8, _SHIFT)
        small = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA)
        return small.astype(np.float32) / 255.0

    @staticmethod
    def bounds(outlines) -> tuple[int, int, int, int] | None:
        """Integer pixel box (x0, y0, x1, y1) enclosing the outlines, or None if none."""
        lo = np.array([np.inf, np.inf])
        hi = -lo
        for px in outlines:
            lo = np.minimum(lo, px.min(axis=0))
            hi = np.maximum(hi, px.max(axis=0))
        if not np.isfinite(lo).all():
            return None
        return (
            int(np.floor(lo[0])),
            int(np.floor(lo[1])),
            int(np.ceil(hi[0])) + 1,
            int(np.ceil(hi[1])) + 1,
        )


def _pad(
    roi: tuple[int, int, int, int], pad: int, shape: tuple[int, ...]
) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = roi
    h, w = shape[:2]
    return max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad)


def _inset(poly: np.ndarray, d: float) -> np.ndarray:
    """Move every edge of a closed polygon inward by ``d`` (mitred vertices)."""
    if len(poly) < 3:
        return poly
    nxt = _next(poly)
    edge = nxt - poly
    length = np.linalg.norm(edge, axis=1, keepdims=True)
    keep = length[:, 0] > 1e-9
    if not keep.all():  # drop repeated vertices, which have no direction
        poly = poly[keep]
        if len(poly) < 3:
            return poly
        nxt = _next(poly)
        edge = nxt - poly
        length = np.linalg.norm(edge, axis=1, keepdims=True)
    normal = np.column_stack([-edge[:, 1], edge[:, 0]]) / length
    area2 = np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1])
    if area2 < 0:
        normal = -normal
    prev = _prev(normal)
    denom = 1.0 + np.sum(normal * prev, axis=1, keepdims=True)
    # a mitre on a spike would shoot off to infinity; bevel those instead
    miter = np.where(denom > 0.2, (normal + prev) / np.maximum(denom, 0.2), normal)
    return poly + d * miter


def upsample(image: np.ndarray, factor: int) -> np.ndarray:
    """Each pixel repeated ``factor``× along both axes (np.repeat twice, at a fifth the cost).

    cv2's INTER_NEAREST at an integer factor picks source pixel ⌊x / factor⌋: a repeat.
    """
    h, w = image.shape[:2]
    return cv2.resize(image, (w * factor, h * factor), interpolation=cv2.INTER_NEAREST)


def split_rows(array: np.ndarray, sizes: np.ndarray) -> list[np.ndarray]:
    """``array`` cut into consecutive runs of ``sizes`` rows (views): np.split's result at
    a quarter of its cost, which is mostly per-piece overhead (a frame cuts ~200 pieces)."""
    ends = np.cumsum(sizes).tolist()
    return [array[i:j] for i, j in zip([0, *ends[:-1]], ends, strict=True)]


def _next_index(sizes: np.ndarray) -> np.ndarray:
    """Index of each vertex's successor in concatenated closed polygons of ``sizes``."""
    idx = np.arange(int(sizes.sum())) + 1
    ends = np.cumsum(sizes)
    idx[ends - 1] = ends - sizes  # the last vertex of each polygon wraps to its first
    return idx


def _inset_many(poly: np.ndarray, sizes: np.ndarray, d: float) -> np.ndarray | None:
    """:func:`_inset` of concatenated closed polygons of ``sizes`` (each ≥ 3 vertices).

    None if any polygon has a repeated vertex (which :func:`_inset` drops).
    """
    if (sizes < 3).any():
        return None
    nxt_i = _next_index(sizes)
    prev_i = np.empty_like(nxt_i)
    prev_i[nxt_i] = np.arange(len(nxt_i))
    nxt = poly[nxt_i]
    edge = nxt - poly
    length = np.linalg.norm(edge, axis=1, keepdims=True)
    if not (length[:, 0] > 1e-9).all():
        return None
    normal = np.column_stack([-edge[:, 1], edge[:, 0]]) / length
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    area2 = np.add.reduceat(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1], starts)
    normal = np.where(np.repeat(area2 < 0, sizes)[:, None], -normal, normal)
    prev = normal[prev_i]
    denom = 1.0 + np.sum(normal * prev, axis=1, keepdims=True)
    # a mitre on a spike would shoot off to infinity; bevel those instead
    miter = np.where(denom > 0.2, (normal + prev) / np.maximum(denom, 0.2), normal)
    return poly + d * miter
