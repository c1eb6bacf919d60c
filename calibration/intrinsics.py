"""Camera intrinsics from several views of a planar board (Zhang's method, cv2.calibrateCamera).

Pure: takes the corners already found in each image (see :func:`detect_board`), returns K,
distortion, the RMS and per-view reprojection errors, which views were rejected as
outliers or as repeats of another view, and how well the views covered the image.

Degenerate sets are refused rather than calibrated: the same view given several times
counts once (a repeated view adds no constraint on K, yet would shrink the estimated
uncertainty as if it did), and a result whose focal length is not pinned down by the
views (standard deviation above :data:`MAX_FOCAL_SD` of the focal length, as with one view or
boards that all face the camera the same way) raises instead of being written.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import BoardDetection
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.uncertainty import intrinsics_covariance

# two views whose common corners lie on average closer than this are the same view [px]
DUPLICATE_VIEW_PX = 1.0
# largest accepted standard deviation of fx, fy as a fraction of the focal length
MAX_FOCAL_SD = 0.02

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
    duplicate_views: tuple[int, ...] = ()  # repeats of an earlier view, by view index
    focal_sd_px: tuple[float, float] = (0.0, 0.0)  # standard deviation of (fx, fy)
    # OpenCV's stdDeviationsIntrinsics for the fitted θ (fx fy cx cy k1 k2 p1 p2 k3 …)
    std_deviations_intrinsics: np.ndarray | None = None
    covariance: np.ndarray | None = None  # Σ_θ, P×P, same order (calibration/uncertainty.py)
    corners_px: np.ndarray | None = None  # (N, 2) every corner of every used view
    grid: GridCoverage | None = None  # 4x4 coverage


_GRID_ROWS = ("top", "upper middle", "lower middle", "bottom")
_GRID_COLS = ("left", "centre-left", "centre-right", "right")


@dataclass(frozen=True)
class GridCoverage:
    """Which cells of an n×n grid over the image held corners in some used view."""

    covered: np.ndarray  # (n, n) bool, [row, col]

    @property
    def empty_cells(self) -> list[tuple[int, int]]:
        n = self.covered.shape[0]
        return [(r, c) for r in range(n) for c in range(n) if not self.covered[r, c]]

    def describe(self) -> str:
        """The empty cells by name, and the views to add ('' when complete)."""
        empty = self.empty_cells
        if not empty:
            return ""
        n = self.covered.shape[0]
        names = []
        for r, c in empty:
            if n == 4:
                names.append(f"{_GRID_ROWS[r]} {_GRID_COLS[c]}")
            else:
                names.append(f"row {r + 1} col {c + 1}")
        edge = [(r, c) for r, c in empty if r in (0, n - 1) or c in (0, n - 1)]
        advice = (
            "add views with the board held so that its corners reach the image's edges there"
            if edge
            else "add views with the board nearer the centre"
        )
        return f"{len(empty)} of {n * n} cells hold no corner: {', '.join(names)}; {advice}"

    def text(self) -> str:
        """The grid as rows of '#' (corners seen) and '.' (none)."""
        return "\n".join("".join("#" if v else "." for v in row) for row in self.covered)


def grid_coverage_of(
    points_px: Sequence[np.ndarray], image_size: tuple[int, int], n: int = 4
) -> GridCoverage:
    """n×n coverage of the image by the union of the given corner sets."""
    w, h = image_size
    covered = np.zeros((n, n), dtype=bool)
    for pts in points_px:
        if len(pts) == 0:
            continue
        col = np.clip((pts[:, 0] * n // w).astype(int), 0, n - 1)
        row = np.clip((pts[:, 1] * n // h).astype(int), 0, n - 1)
        covered[row, col] = True
    return GridCoverage(covered)


def coverage_of(points_px: Sequence[np.ndarray], image_size: tuple[int, int]) -> Coverage:
    """3x3 coverage of the image by the union of the given corner sets."""
    w, h = image_size
    covered = np.zeros((3, 3), dtype=bool)
    for pts in points_px:
        col = np.clip((pts[:, 0] * 3 // w).astype(int), 0, 2)
        row = np.clip((pts[:, 1] * 3 // h).astype(int), 0, 2)
        covered[row, col] = True
    return Coverage(covered)


def _same_view(a: BoardDetection, b: BoardDetection) -> bool:
    """True if ``a`` and ``b`` show the board in the same place (common corners within
    :data:`DUPLICATE_VIEW_PX`): one view given twice, or a board that did not move."""
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    if len(common) < 4:
        return False
    d = np.linalg.norm(a.image_points_px[ia] - b.image_points_px[ib], axis=1)
    return float(np.median(d)) < DUPLICATE_VIEW_PX


def _calibrate(views: list[BoardDetection], image_size: tuple[int, int], flags: int):
    obj = [v.object_points_m.astype(np.float32) for v in views]
    img = [v.image_points_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, k, dist, rvecs, tvecs, sd_intrinsics, _, _ = cv2.calibrateCameraExtended(
        obj, img, image_size, None, None, flags=flags, criteria=criteria
    )
    per_view = []
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(v.object_points_m, r, t, k, dist)
        err = proj.reshape(-1, 2) - v.image_points_px
        per_view.append(float(np.sqrt(np.mean(np.sum(err * err, axis=1)))))
    return float(rms), k, dist.reshape(-1), per_view, sd_intrinsics.reshape(-1), rvecs, tvecs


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
        Fewer than ``min_views`` (≥ 2) distinct usable views, or views that leave the focal
        length undetermined.
    """
    if min_views < 2:
        raise CalibrationError(f"min_views must be at least 2, got {min_views}")
    usable = [(i, d) for i, d in enumerate(detections) if d is not None and len(d.ids) >= 6]
    indexed: list[tuple[int, BoardDetection]] = []
    duplicates: list[int] = []
    for i, d in usable:
        if any(_same_view(d, other) for _, other in indexed):
            duplicates.append(i)
        else:
            indexed.append((i, d))
    if len(indexed) < min_views:
        repeats = f" ({len(duplicates)} repeat an earlier view)" if duplicates else ""
        raise CalibrationError(
            f"only {len(indexed)} distinct usable view(s){repeats}, at least {min_views} are needed"
        )
    flags = cv2.CALIB_RATIONAL_MODEL if rational else 0
    views = [d for _, d in indexed]
    rms, k, dist, per_view, sd_all, rvecs, tvecs = _calibrate(views, image_size, flags)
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
        rms, k, dist, per_view, sd_all, rvecs, tvecs = _calibrate(views, image_size, flags)
    sd = sd_all[:2]
    focal = np.array([k[0, 0], k[1, 1]])
    if not (np.all(np.isfinite(sd)) and np.all(sd <= MAX_FOCAL_SD * focal)):
        raise CalibrationError(
            f"the views do not determine the focal length (fx {focal[0]:.0f} ± {sd[0]:.3g} px, "
            f"fy {focal[1]:.0f} ± {sd[1]:.3g} px; at most ±{MAX_FOCAL_SD:.0%} is accepted): "
            "add views with the board tilted in different directions"
        )
    return IntrinsicsResult(
        camera_matrix=k,
        dist_coeffs=dist,
        image_size=(int(image_size[0]), int(image_size[1])),
        rms_px=rms,
        per_view_rms_px={i: e for (i, _), e in zip(indexed, per_view, strict=True)},
        rejected_views=rejected,
        coverage=coverage_of([d.image_points_px for d in views], image_size),
        duplicate_views=tuple(duplicates),
        focal_sd_px=(float(sd[0]), float(sd[1])),
        std_deviations_intrinsics=sd_all[: 4 + dist.size].copy(),
        covariance=intrinsics_covariance(
            [v.object_points_m for v in views],
            [v.image_points_px for v in views],
            k,
            dist,
            rvecs,
            tvecs,
        )[0],
        corners_px=np.vstack([v.image_points_px for v in views]),
        grid=grid_coverage_of([d.image_points_px for d in views], image_size),
    )
