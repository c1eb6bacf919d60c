"""Vision as the loop uses it: the path once at start-up, the robot's pose every frame.

Keeps the one piece of state vision needs between frames — the last accepted detection,
for the search window and the jump check — so that vision/ itself stays pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmrtrack.app.config import Config
from wmrtrack.app.loop import PoseMeasurement
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.control.path import ReferencePath
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.vision.marker import (
    FLAG_DUPLICATE_ID,
    FLAG_HEADING_JUMP,
    FLAG_HIGH_RESIDUAL,
    FLAG_POSITION_JUMP,
    FLAG_TIME_NOT_INCREASING,
    MarkerDetection,
    MarkerDetector,
    roi_around,
)
from wmrtrack.vision.path_check import PathCheck, check_path
from wmrtrack.vision.path_line import PathLine, detect_path, robot_exclusion_px, tape_width_px_max
from wmrtrack.vision.pose_uncertainty import PoseUncertainty, pose_uncertainty

# a detection carrying one of these is logged but never steers the robot. High residual:
# corners that do not make the marker's square on the floor (a clean detection fits to
# < 0.1 mm, the limit is 3 mm) come with a heading that can be degrees off, and eq. 23
# turns that straight into ω; one frame without a pose costs the loop nothing (odometry
# carries the last one), one wrong pose costs millimetres of e2.
REJECT_FLAGS = frozenset(
    {
        FLAG_POSITION_JUMP,
        FLAG_HEADING_JUMP,
        FLAG_TIME_NOT_INCREASING,
        FLAG_DUPLICATE_ID,
        FLAG_HIGH_RESIDUAL,
    }
)
ROBOT_RADIUS_M = 0.17  # [m] hides the body (and its shadow) from the tape search
# Heading and curvature of a measured line. The sub-millimetre ripple of the centreline
# gives ±1.3° of heading at σ = 20 mm and ±0.4° at 40 mm (synthetic paper scenario), and a
# curvature noise against the equally smoothed tape of 0.24 m⁻¹ median over the real-floor
# scenes (1.27 on worn tape) at 20 mm, 0.05 (0.72) at 40 mm. The default law does not feed
# κ straight into ω: its turn rate follows the heading lag, which relaxes over d = 80 mm
# (control/heading_lag.py) and so filters that noise, while 40 mm spreads each curvature step
# over ±80 mm. 20 mm: through vision at 0.1 m/s, S-curve 0.26 → 0.18 mm RMS, tight turn
# 0.33 → 0.21 mm, chatter unchanged (benchmarks/bench_controllers.py).
REFERENCE_SMOOTH_M = 0.02


@dataclass(frozen=True)
class FrameResult:
    """What vision made of one frame."""

    detection: MarkerDetection | None  # as detected, flags included
    measurement: PoseMeasurement | None  # what the controller gets (None: not usable)
    uncertainty: PoseUncertainty | None = None  # of the detection's pose


class Perception:
    def __init__(
        self, camera: CameraModel, cfg: Config, covariance: np.ndarray | None = None
    ) -> None:
        """``covariance``: the calibration's (calibration/uncertainty.py); without it a
        pose's uncertainty is the marker corners' share only."""
        self.camera = camera
        self.covariance = covariance
        self.cfg = cfg
        self.detector = MarkerDetector(camera, cfg.marker)
        self._last: MarkerDetection | None = None
        self._tape = None  # the tape's appearance as found by find_path
        self._tape_px = tape_width_px_max(camera, cfg.tape.width_m)

    def reset(self) -> None:
        self._last = None

    def find_path(
        self,
        image: np.ndarray,
        near_xy_m: tuple[float, float] | None = None,
        robot_in_view: bool = False,
    ) -> PathLine:
        """The tape centreline, starting at the end nearest ``near_xy_m`` (the robot).

        With ``robot_in_view`` the robot's body is masked out of the tape search and the
        tape it hides is bridged: at ``near_xy_m`` (from the marker, or the start position a
        user gave), else at the last accepted pose. A survey of the empty floor needs no
        mask. The tape's appearance found ("auto") is kept for :meth:`check_path`.
        """
        if near_xy_m is None and robot_in_view and self._last is not None:
            near_xy_m = (self._last.pose.x_m, self._last.pose.y_m)
        exclude = None
        if robot_in_view and near_xy_m is not None:
            exclude = [self._robot_px(near_xy_m)]
        line = detect_path(
            image, self.camera, self.cfg.tape, self.cfg.path_detection, near_xy_m, exclude
        )
        self._tape = line.tape
        return line

    def check_path(self, image: np.ndarray, line: PathLine) -> PathCheck:
        """The tape in ``image`` measured along ``line`` where the robot (at its last
        accepted pose) does not hide it; see :mod:`wmrtrack.vision.path_check`."""
        tape = self._tape or line.tape or self.cfg.tape
        exclude = None
        if self._last is not None:
            exclude = [self._robot_px((self._last.pose.x_m, self._last.pose.y_m))]
        return check_path(image, self.camera, tape, line.points_m, self._tape_px, exclude)

    def _robot_px(self, xy_m: tuple[float, float]) -> np.ndarray:
        return robot_exclusion_px(self.camera, xy_m, ROBOT_RADIUS_M, self.cfg.marker.height_m)

    def reference_path(self, line: PathLine) -> ReferencePath:
        return ReferencePath.from_polyline(line.points_m, smooth_m=REFERENCE_SMOOTH_M)

    def locate(self, frame: Frame) -> FrameResult:
        """The robot pose in ``frame``; jumps relative to the last good pose are refused."""
        roi = roi_around(self._last, self.camera.image_size) if self._last else None
        det = self.detector.detect(frame.image, frame.t_s, previous=self._last, roi=roi)
        if det is None:
            return FrameResult(None, None)
        unc = pose_uncertainty(det, self.cfg.marker, self.camera, self.covariance)
        if det.flags & REJECT_FLAGS:
            return FrameResult(det, None, unc)
        self._last = det
        return FrameResult(det, PoseMeasurement(det.pose, frame.t_s), unc)


def pose_error(
    det: MarkerDetection, true_x: float, true_y: float, true_h: float
) -> tuple[float, float]:
    """(position error [m], heading error [rad]) of a detection against the truth."""
    p = det.pose
    dh = math.atan2(math.sin(p.heading_rad - true_h), math.cos(p.heading_rad - true_h))
    return math.hypot(p.x_m - true_x, p.y_m - true_y), dh
