"""Fixed floor markers in an image: ArUco markers taped flat on the floor (see
calibration/floor_markers.py), their corners to a fraction of a pixel.

The corners are refined from the markers' straight outer edges as the robot's marker's are
(vision/quad_edges.py): ArUco's own corner refinement is off by a tenth of a pixel or more on
a marker a few dozen pixels wide, which is a fifth of a millimetre on the floor, a tenth of
the tolerance a camera check works to.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.calibration.boards import aruco_dictionary
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.vision.marker import small_marker_parameters
from wmrtrack.vision.quad_edges import refine_corners_normalised

_MARGIN_PX = 16  # grey margin round a marker for the edge refinement [px]


@dataclass(frozen=True)
class FloorMarkerSighting:
    """The markers found: id → corners (4, 2) [px], ArUco order; and the ids seen more
    than once, which are left out (which of the two is the recorded one is unknowable)."""

    corners_px: dict[int, np.ndarray]
    duplicate_ids: tuple[int, ...] = ()


def _detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    # as the robot's marker: small markers, a quiet zone close to the border, bits sampled
    # away from blurred cell boundaries
    return cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), small_marker_parameters())


def find_floor_markers(
    image: np.ndarray,
    camera: CameraModel,
    dictionary: str,
    ids: Collection[int] | None = None,
    exclude: Collection[int] = (),
) -> FloorMarkerSighting:
    """The markers of ``dictionary`` in ``image`` (BGR or grey): those in ``ids`` (None:
    any) and not in ``exclude`` (the robot's marker, a board's markers)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, found_ids, _ = _detector(dictionary).detectMarkers(grey)
    if found_ids is None:
        return FloorMarkerSighting({})
    cells = int(aruco_dictionary(dictionary).markerSize) + 2
    wanted: dict[int, list[np.ndarray]] = {}
    for c, i in zip(corners, found_ids.reshape(-1), strict=True):
        i = int(i)
        if i in exclude or (ids is not None and i not in ids):
            continue
        wanted.setdefault(i, []).append(c.reshape(4, 2).astype(np.float64))
    out = {i: _refined(grey, cs[0], camera, cells) for i, cs in wanted.items() if len(cs) == 1}
    duplicates = tuple(sorted(i for i, cs in wanted.items() if len(cs) > 1))
    return FloorMarkerSighting(out, duplicates)


def _refined(grey: np.ndarray, corners_px: np.ndarray, camera: CameraModel, cells: int):
    """The corners from the marker's edges; ArUco's when an edge cannot be measured."""
    h, w = grey.shape[:2]
    x0 = int(max(0, np.floor(corners_px[:, 0].min()) - _MARGIN_PX))
    y0 = int(max(0, np.floor(corners_px[:, 1].min()) - _MARGIN_PX))
    x1 = int(min(w, np.ceil(corners_px[:, 0].max()) + _MARGIN_PX))
    y1 = int(min(h, np.ceil(corners_px[:, 1].max()) + _MARGIN_PX))
    norm = refine_corners_normalised(
        grey[y0:y1, x0:x1], corners_px, camera, cells, origin_px=(x0, y0)
    )
    if norm is None:
        return corners_px
    refined = camera.distort_normalised(norm)
    # a refinement that wandered off (an edge pulled by tape running past the marker) is
    # worse than none
    if not np.isfinite(refined).all() or np.abs(refined - corners_px).max() > 1.5:
        return corners_px
    return refined
