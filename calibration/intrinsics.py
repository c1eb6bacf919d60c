"""Camera intrinsics from several views of a planar board (Zhang's method, cv2.calibrateCamera).

Pure: takes the corners already found in each image (see :func:`detect_board`), returns K,
distortion, the RMS and per-view reprojection errors, which views were rejected as
outliers, and how well the views covered the image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import BoardDetection
from wmrtrack.calibration.errors import CalibrationError

_REGION_NAMES = (
    ("top-left", "top", "top-right"),
    ("left", "centre", "right"),
    ("bottom-left", "bottom", "bottom-right"),
)


@dataclass(frozen=True)
class Coverage:
    """Which cells of a 3x3 grid over the image held board corners in some used view."""

    covered: np.ndarray  # (3, 3) bool, [row, col]

    @property
    def missing(self) -> list[str]:
        return [_REGION_NAMES[r][c] for r in range(3) for c in range(3) if not self.covered[r, c]]

    @property
    def fraction(self) -> float:
        return float(self.covered.mean())


@dataclass(frozen=True)
class IntrinsicsResult:
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    rms_px: float
    per_view_rms_px: dict[int, float]  # view index -> RMS [px], for every used view
    rejected_views: tuple[int, ...]  # outliers, by view index
    coverage: Coverage


def coverage_of(points_px: Sequence[np.ndarray], image_size: tuple[int, int]) -> Coverage:
    """3x3 coverage of the image by the union of the given corner sets."""
    w, h = image_size
    covered = np.zeros((3, 3), dtype=bool)
    for pts in points_px:
        col = np.clip((pts[:, 0] * 3 // w).astype(int), 0, 2)
        row = np.clip((pts[:, 1] * 3 // h).astype(int), 0, 2)
        covered[row, col] = True
    return Coverage(covered)


def _calibrate(
    views: list[BoardDetection], image_size: tuple[int, int], flags: int
) -> tuple[float, np.ndarray, np.ndarray, list[float]]:
    obj = [v.object_points_m.astype(np.float32) for v in views]
    img = [v.image_points_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, image_size, None, None, flags=flags, criteria=criteria
    )
    per_view = []
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(v.object_points_m, r, t, k, dist)
        err = proj.reshape(-1, 2) - v.image_points_px
        per_view.append(float(np.sqrt(np.mean(np.sum(err * err, axis=1)))))
    return float(rms), k, dist.reshape(-1), per_view


def calibrate_intrinsics(
    detections: Sequence[BoardDetection | None],
    image_size: tuple[int, int],
    *,
    rational: bool = False,
    min_views: int = 5,
    outlier_factor: float = 3.0,
    outlier_floor_px: float = 0.5,
) -> IntrinsicsResult:
    """Calibrate from per-view detections (None: board not found in that view).

    A view whose RMS exceeds ``outlier_factor`` × the median and ``outlier_floor_px`` is
    rejected, once, and the rest are calibrated again.

    Raises
    ------
    CalibrationError
        Fewer than ``min_views`` usable views.
    """
    indexed = [(i, d) for i, d in enumerate(detections) if d is not None and len(d.ids) >= 6]
    if len(indexed) < min_views:
        raise CalibrationError(
            f"only {len(indexed)} usable view(s), at least {min_views} are needed"
        )
    flags = cv2.CALIB_RATIONAL_MODEL if rational else 0
    views = [d for _, d in indexed]
    rms, k, dist, per_view = _calibrate(views, image_size, flags)
    median = float(np.median(per_view))
    limit = max(outlier_factor * median, outlier_floor_px)
    keep = [j for j, e in enumerate(per_view) if e <= limit]
    rejected = tuple(indexed[j][0] for j in range(len(indexed)) if j not in keep)
    if rejected:
        if len(keep) < min_views:
            raise CalibrationError(
                f"only {len(keep)} view(s) left after rejecting outliers {list(rejected)}, "
                f"at least {min_views} are needed"
            )
        indexed = [indexed[j] for j in keep]
        views = [d for _, d in indexed]
        rms, k, dist, per_view = _calibrate(views, image_size, flags)
    return IntrinsicsResult(
        camera_matrix=k,
        dist_coeffs=dist,
        image_size=(int(image_size[0]), int(image_size[1])),
        rms_px=rms,
        per_view_rms_px={i: e for (i, _), e in zip(indexed, per_view, strict=True)},
        rejected_views=rejected,
        coverage=coverage_of([d.image_points_px for d in views], image_size),
    )
