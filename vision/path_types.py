"""The values path detection works with and returns, shared by its stages."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmrtrack.vision.tape_mask import TapeSpec


class PathDetectionError(ValueError):
    """No one open path in the image (no tape, only pieces of another width, a real branch,
    a closed loop); ``pieces_m`` the floor polylines that were seen, for an overlay."""

    def __init__(self, message: str, pieces_m: tuple[np.ndarray, ...] = ()) -> None:
        super().__init__(message)
        self.pieces_m = pieces_m


@dataclass(frozen=True)
class PathSettings:
    """How the centreline is extracted and output.

    ``step_m`` output spacing; ``smooth_m`` Gaussian smoothing along the path; ``max_gap_m``
    the longest hidden stretch bridged; ``min_fragment_m`` shorter isolated pieces are dirt,
    not tape; ``min_path_m`` a shorter path is a stray strip, not a path;
    ``max_start_distance_m`` how far from the robot (the start point) the path's nearest
    piece may be; ``topology_scale`` the image scale the skeleton is computed at (the centre
    is always measured at full resolution).
    """

    step_m: float = 0.005
    smooth_m: float = 0.004
    max_gap_m: float = 0.5
    min_fragment_m: float = 0.04
    max_turn_into_gap_deg: float = 60.0
    topology_scale: float = 0.5
    min_path_m: float = 0.2
    max_start_distance_m: float = 0.35

    def __post_init__(self) -> None:
        for name in (
            "step_m",
            "max_gap_m",
            "min_fragment_m",
            "topology_scale",
            "min_path_m",
            "max_start_distance_m",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class PathLine:
    """The detected centreline.

    ``points_m`` (N, 2) floor metres, ordered from the end nearest the robot, ``step_m``
    apart; ``gaps_m`` arc-length intervals (start, end) bridged without seeing tape;
    ``width_m`` the median measured tape width; ``others_m`` the pieces of tape seen but
    left out of the path (distractors, the other strand of a crossing, a cable), floor
    polylines; ``tape`` what the tape looked like (with ``polarity = "auto"`` resolved).
    """

    points_m: np.ndarray
    length_m: float
    gaps_m: tuple[tuple[float, float], ...]
    width_m: float
    others_m: tuple[np.ndarray, ...] = ()
    tape: TapeSpec | None = None
