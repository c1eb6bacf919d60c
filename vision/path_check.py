"""Is the tape still where the path was found? (DESIGN.md's data flow: detect the path once,
re-check it periodically.)

The path's own points are profiled across in the current frame, where the robot does not
hide them, and the tape's centre is measured there as at start-up. A tape pulled or a camera
bumped shows as a consistent offset of the visible tape, or as tape no longer found where
the path runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.vision.centreline import Sampler, centre_profile, resample
from wmrtrack.vision.tape_mask import TapeSpec, make_planes, usable_mask

_CHECK_STEP_M = 0.02  # one profile every 2 cm: a few dozen per metre are plenty for a median


@dataclass(frozen=True)
class PathCheck:
    """``visible`` path samples the camera sees (not hidden by the robot, in the image),
    ``found`` those where the tape was found, ``median_offset_m`` the median distance of
    the tape's centre from the path there (NaN when none was found)."""

    visible: int
    found: int
    median_offset_m: float

    def problem(self, max_offset_m: float, min_found_share: float = 0.5) -> str:
        """Why the path can no longer be trusted, or "" when it can."""
        if self.visible == 0:
            return ""  # nothing to judge by (the robot hides the rest): no news
        if self.found < min_found_share * self.visible:
            return (
                f"the tape is found at only {self.found} of {self.visible} visible places "
                "along the path"
            )
        if self.median_offset_m > max_offset_m:
            return (
                f"the visible tape lies {self.median_offset_m * 1e3:.1f} mm from the path "
                f"(median of {self.found}), more than {max_offset_m * 1e3:.1f} mm"
            )
        return ""


def check_path(
    image: np.ndarray,
    camera: CameraModel,
    tape: TapeSpec,
    points_m: np.ndarray,
    tape_px: float,
    exclude_px: list[np.ndarray] | None = None,
) -> PathCheck:
    """Measure the tape at the path's ``points_m`` in ``image`` (``tape`` as resolved when
    the path was found: an explicit polarity, not "auto")."""
    h, w = image.shape[:2]
    usable = usable_mask((h, w), exclude_px)
    pts = resample(np.asarray(points_m, dtype=np.float64), _CHECK_STEP_M)
    px = camera.project(np.column_stack([pts, np.zeros(len(pts))]))
    ok = np.all(np.isfinite(px), axis=1)
    ok &= (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    u = np.clip(np.round(px[:, 0]), 0, w - 1).astype(int)
    v = np.clip(np.round(px[:, 1]), 0, h - 1).astype(int)
    ok &= usable[v, u] > 0
    if not ok.any():
        return PathCheck(0, 0, math.nan)
    sampler = Sampler(camera, make_planes(image, tape, tape_px), usable)
    centres, _, valid = centre_profile(sampler, pts, tape.width_m, 0.15 * tape.contrast)
    found = ok & valid
    if not found.any():
        return PathCheck(int(ok.sum()), 0, math.nan)
    off = np.linalg.norm(centres[found] - pts[found], axis=1)
    return PathCheck(int(ok.sum()), int(found.sum()), float(np.median(off)))
