"""Fixed floor markers: ArUco markers taped flat on the floor beside the path, whose floor
positions `calibrate floor` records so that a later image can tell whether the camera moved
(calibration/check.py) without laying the floor board back in its place.

Their positions are measured through the calibration that records them (each corner's ray
meets z = 0), so they say nothing about the calibration's own accuracy: only whether the
camera still maps them where it did. Pure values and geometry; the calibration file
(calib_file.py) stores them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from wmrtrack.calibration.boards import BoardError, aruco_dictionary
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.errors import CalibrationError


@dataclass(frozen=True)
class FloorMarkers:
    """Recorded floor markers: ids and each one's four corners on the floor.

    ``corners_m`` is (N, 4, 2): floor x, y [m] of marker ``ids[i]``'s corners in ArUco order
    (top-left, top-right, bottom-right, bottom-left of the printed marker).
    """

    dictionary: str
    ids: tuple[int, ...]
    corners_m: np.ndarray

    def __post_init__(self) -> None:
        corners = np.array(self.corners_m, dtype=np.float64)
        if corners.ndim != 3 or corners.shape[1:] != (4, 2) or len(corners) != len(self.ids):
            raise CalibrationError(
                f"floor_markers: corners must be ({len(self.ids)}, 4, 2), got {corners.shape}"
            )
        if not len(self.ids):
            raise CalibrationError("floor_markers: no markers")
        if not np.isfinite(corners).all():
            raise CalibrationError("floor_markers: contains non-finite values")
        try:
            n_ids = aruco_dictionary(self.dictionary).bytesList.shape[0]
        except BoardError:
            raise CalibrationError(
                f"floor_markers_dictionary: unknown ArUco dictionary {self.dictionary!r}"
            ) from None
        ids = tuple(int(i) for i in self.ids)
        bad = [i for i in ids if not 0 <= i < n_ids]
        if bad:
            raise CalibrationError(
                f"floor_markers: id {bad[0]} is not in {self.dictionary} (ids 0..{n_ids - 1})"
            )
        if len(set(ids)) != len(ids):
            raise CalibrationError("floor_markers: an id is recorded twice")
        corners.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "corners_m", corners)

    def corners_of(self, marker_id: int) -> np.ndarray:
        """Marker ``marker_id``'s corners (4, 3) on the floor (z = 0)."""
        xy = self.corners_m[self.ids.index(marker_id)]
        return np.column_stack([xy, np.zeros(4)])

    def as_rows(self) -> np.ndarray:
        """(N, 9): id, then x0 y0 … x3 y3 [m]: the calibration file's ``floor_markers``."""
        return np.column_stack([np.array(self.ids, np.float64), self.corners_m.reshape(-1, 8)])

    @classmethod
    def from_rows(cls, dictionary: str, rows: np.ndarray) -> FloorMarkers:
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 9:
            raise CalibrationError(
                f"floor_markers: must have 9 columns (id, 4 corners x y), got {rows.shape}"
            )
        ids = rows[:, 0]
        if not (np.isfinite(ids).all() and (ids == np.round(ids)).all()):
            raise CalibrationError("floor_markers: the first column (ids) must hold integers")
        return cls(dictionary, tuple(int(i) for i in ids), rows[:, 1:].reshape(-1, 4, 2))


def measure_floor_markers(
    camera: CameraModel, dictionary: str, corners_px: Mapping[int, np.ndarray]
) -> FloorMarkers | None:
    """The markers' floor positions: each detected corner (4, 2) [px] through ``camera``'s
    ray onto z = 0. None when there are none; markers whose corners miss the floor (above
    the horizon) are left out."""
    ids, corners = [], []
    for marker_id in sorted(corners_px):
        floor = camera.intersect_plane(np.asarray(corners_px[marker_id], np.float64), 0.0)
        if np.isfinite(floor).all():
            ids.append(int(marker_id))
            corners.append(floor[:, :2])
    if not ids:
        return None
    return FloorMarkers(dictionary, tuple(ids), np.array(corners))
