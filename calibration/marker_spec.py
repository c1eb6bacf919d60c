"""The robot's marker: what is printed on it and how it sits on the robot.

One definition, below both the renderer (drivers/sim/) that draws it and the detector
(vision/) that finds it, so that neither depends on the other. Like the calibration boards
beside it, it is a printed target the camera sees.

Conventions: the marker lies face up with the top edge of the printed image (ArUco corner
0 → 1) at the robot's front; ``offset_m`` is the marker centre in the robot frame (x forward,
y left) relative to the axle centre P_o, and ``yaw_rad`` turns the marker in that frame
(robot heading = marker heading − yaw_rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmrtrack.calibration.boards import BoardError, aruco_dictionary


class MarkerError(ValueError):
    """A marker specification that cannot be used (unknown dictionary, bad id or size)."""


@dataclass(frozen=True)
class MarkerSpec:
    """Which marker to look for and how it sits on the robot.

    Parameters
    ----------
    dictionary
        Name of a cv2.aruco predefined dictionary, e.g. ``"DICT_4X4_50"``.
    marker_id
        Id within that dictionary.
    size_m
        Side of the black square (outer edge of the border) [m].
    height_m
        Height of the marker face above the floor [m].
    offset_m
        Marker centre in the robot frame (x forward, y left) relative to the axle centre [m].
    yaw_rad
        The marker's turn in the robot frame: robot heading = marker heading − yaw_rad.
    """

    dictionary: str = "DICT_4X4_50"
    marker_id: int = 0
    size_m: float = 0.08
    height_m: float = 0.15
    offset_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.size_m) and self.size_m > 0.0):
            raise MarkerError(f"marker size must be > 0 m, got {self.size_m!r}")
        if not (math.isfinite(self.height_m) and self.height_m >= 0.0):
            raise MarkerError(f"marker height must be ≥ 0 m, got {self.height_m!r}")
        if len(self.offset_m) != 2 or not all(math.isfinite(v) for v in self.offset_m):
            raise MarkerError(f"marker offset must be two finite numbers, got {self.offset_m}")
        try:
            dictionary = aruco_dictionary(self.dictionary)
        except BoardError:
            raise MarkerError(
                f"unknown ArUco dictionary {self.dictionary!r} (expected e.g. 'DICT_4X4_50')"
            ) from None
        n_ids = dictionary.bytesList.shape[0]
        if not 0 <= self.marker_id < n_ids:
            raise MarkerError(
                f"marker id {self.marker_id} is not in {self.dictionary} (ids 0..{n_ids - 1})"
            )
