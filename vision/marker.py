"""The robot's pose from the ArUco marker on its top plate.

The marker lies flat at a known height h above the floor. Each refined corner's viewing ray
is intersected with the plane z = h (DESIGN.md, "Frames"): neither a single-marker solvePnP
(depth along the ray is poorly conditioned for a marker a few dozen pixels wide) nor the
floor homography (which ignores h and is off by ~h·ρ/(H − h)). The four floor-plane corners
give the marker centre and, by a rigid fit of the known square, its heading; the mount offset
turns that into the axle-centre pose P_o of the paper (the tracking point P = P_o + d·(cos φ,
sin φ), eq. 15, is the control core's business).

Conventions (shared with drivers/sim/synthetic_camera.py): the marker lies face up with the top
edge of the printed image (ArUco corner 0 → 1) at the robot's front, so corner 0 is
front-left, 1 front-right, 2 rear-right, 3 rear-left; the marker's *heading* is the direction
its top points. ``offset_m`` is the marker centre in the robot frame (x forward, y left)
relative to P_o, and ``yaw_rad`` turns the marker in that frame (robot heading = marker
heading − yaw_rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from wmrtrack.calibration.boards import aruco_dictionary
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import Pose, wrap_angle
from wmrtrack.vision.quad_edges import refine_corners_normalised

# cv2.aruco's corners (TL, TR, BR, BL of the printed image) in a frame whose x is the
# marker's heading (its top) and y its left: front-left, front-right, rear-right, rear-left
_UNIT_SQUARE = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]])

# flags a detection can carry; the caller decides what to do with a flagged pose
FLAG_POSITION_JUMP = "position_jump"
FLAG_HEADING_JUMP = "heading_jump"
FLAG_TIME_NOT_INCREASING = "time_not_increasing"
FLAG_HIGH_RESIDUAL = "high_residual"
FLAG_SMALL = "small_in_image"
FLAG_UNREFINED = "edge_refinement_failed"
FLAG_DUPLICATE_ID = "duplicate_id"


_MAX_COARSE_CANDIDATES = 4  # unread half-resolution squares looked at before a full search
_MEASURE_MARGIN_PX = 16  # grey margin round the marker for the refinement [px]
_COARSE_THRESHOLD_OFFSET = 14.0  # [grey levels] of the half-resolution candidate search


@dataclass(frozen=True)
class JumpLimits:
    """How far the robot may plausibly move between two frames.

    A pose is flagged when it moved more than ``max_speed_mps·dt + slack_m`` or turned more
    than ``max_omega_radps·dt + slack_rad`` since the previous one. The slack covers
    measurement noise at short dt.
    """

    max_speed_mps: float = 1.0
    max_omega_radps: float = 6.0
    slack_m: float = 0.01
    slack_rad: float = math.radians(3.0)


@dataclass(frozen=True)
class MarkerQuality:
    """How much to trust a detection.

    ``residual_m`` is the RMS distance of the 4 floor-plane corners from the best-fitting
    square of the known size (0 for a perfect measurement); ``size_px`` the mean side length
    in the image.
    """

    residual_m: float
    size_px: float


@dataclass(frozen=True)
class MarkerDetection:
    """One frame's marker: the robot pose and what it was computed from.

    ``corners_px`` (4, 2) are the refined corners in distorted image pixels (ArUco order
    TL, TR, BR, BL of the printed marker); ``corners_floor_m`` (4, 3) the same corners on the
    plane z = h; ``centre_m`` the marker centre (x, y) on that plane; ``marker_heading_rad``
    the direction the marker's top points.
    """

    marker_id: int
    pose: Pose
    centre_m: tuple[float, float]
    marker_heading_rad: float
    corners_px: np.ndarray = field(repr=False)
    corners_floor_m: np.ndarray = field(repr=False)
    quality: MarkerQuality
    t_s: float
    used_roi: bool = False
    flags: frozenset[str] = frozenset()

    def with_flags(self, extra: frozenset[str]) -> MarkerDetection:
        return MarkerDetection(
            self.marker_id,
            self.pose,
            self.centre_m,
            self.marker_heading_rad,
            self.corners_px,
            self.corners_floor_m,
            self.quality,
            self.t_s,
            self.used_roi,
            self.flags | extra,
        )


def fit_square(corners_xy_m: np.ndarray, size_m: float) -> tuple[np.ndarray, float, float]:
    """Rigid fit of the known square to 4 plane corners (ArUco order).

    Returns
    -------
    centre (2,) [m], marker heading (the direction its top points) [rad], RMS corner
    residual [m].

    .. math:: \\theta = \\operatorname{atan2}\\Big(\\sum_i m_i \\times q_i,
              \\sum_i m_i \\cdot q_i\\Big)

    with m_i the model corners and q_i the measured ones about their centroid: the
    least-squares rotation (2-D Procrustes without scale).
    """
    q = np.asarray(corners_xy_m, dtype=np.float64).reshape(4, 2)
    centre = q.mean(axis=0)
    qc = q - centre
    m = _UNIT_SQUARE * size_m
    cross = float(np.sum(m[:, 0] * qc[:, 1] - m[:, 1] * qc[:, 0]))
    dot = float(np.sum(m[:, 0] * qc[:, 0] + m[:, 1] * qc[:, 1]))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    fitted = m @ np.array([[c, s], [-s, c]]) + centre
    residual = float(np.sqrt(np.mean(np.sum((fitted - q) ** 2, axis=1))))
    return centre, theta, residual


def fit_square_jacobian(corners_xy_m: np.ndarray, size_m: float) -> np.ndarray:
    """Derivative (3, 8) of :func:`fit_square`'s centre (x, y) and heading θ with respect to
    the corners (x0, y0, x1, y1, …), exact: the fit is closed form, so the Jacobian needs no
    eight refits with a step as central differences would.

    With C and D the sums inside θ's atan2 (both linear in the corners: the model square's
    sum is zero, so the centroid drops out), ∂θ = (D ∂C − C ∂D) / (C² + D²); the centre is
    the corners' mean.
    """
    q = np.asarray(corners_xy_m, dtype=np.float64).reshape(4, 2)
    qc = q - q.mean(axis=0)
    m = _UNIT_SQUARE * size_m
    cross = float(np.sum(m[:, 0] * qc[:, 1] - m[:, 1] * qc[:, 0]))
    dot = float(np.sum(m[:, 0] * qc[:, 0] + m[:, 1] * qc[:, 1]))
    d_cross = np.column_stack([-m[:, 1], m[:, 0]]).reshape(-1)
    d_dot = m.reshape(-1)
    jac = np.zeros((3, 8))
    jac[0, 0::2] = 0.25
    jac[1, 1::2] = 0.25
    jac[2] = (dot * d_cross - cross * d_dot) / (cross * cross + dot * dot)
    return jac


def robot_pose_from_marker(
    centre_xy_m: np.ndarray, marker_heading_rad: float, spec: MarkerSpec
) -> Pose:
    """Axle-centre pose P_o from the marker centre and heading and the mount offset."""
    heading = wrap_angle(marker_heading_rad - spec.yaw_rad)
    c, s = math.cos(heading), math.sin(heading)
    ox, oy = spec.offset_m
    # marker centre = P_o + R(φ)·offset
    x = float(centre_xy_m[0]) - (c * ox - s * oy)
    y = float(centre_xy_m[1]) - (s * ox + c * oy)
    return Pose(x, y, heading)


def jump_flags(
    previous: MarkerDetection | None,
    current: MarkerDetection,
    limits: JumpLimits = JumpLimits(),
) -> frozenset[str]:
    """Flags for an implausible change since ``previous`` (empty if none or no previous).

    Pure: the caller keeps the previous detection and decides what a flag means.
    """
    if previous is None:
        return frozenset()
    dt_s = current.t_s - previous.t_s
    if not dt_s > 0.0:
        return frozenset({FLAG_TIME_NOT_INCREASING})
    flags = set()
    moved_m = math.hypot(current.pose.x_m - previous.pose.x_m, current.pose.y_m - previous.pose.y_m)
    if moved_m > limits.max_speed_mps * dt_s + limits.slack_m:
        flags.add(FLAG_POSITION_JUMP)
    turned_rad = abs(wrap_angle(current.pose.heading_rad - previous.pose.heading_rad))
    if turned_rad > limits.max_omega_radps * dt_s + limits.slack_rad:
        flags.add(FLAG_HEADING_JUMP)
    return frozenset(flags)


def roi_around(
    detection: MarkerDetection, image_size: tuple[int, int], margin_px: float = 40.0
) -> tuple[int, int, int, int]:
    """A search window (x0, y0, x1, y1) around a previous detection's corners.

    The margin grows with the marker's size so a fast robot near the camera stays inside.
    """
    pts = detection.corners_px
    grow = max(margin_px, 1.5 * detection.quality.size_px)
    w, h = image_size
    x0 = int(max(0, math.floor(pts[:, 0].min() - grow)))
    y0 = int(max(0, math.floor(pts[:, 1].min() - grow)))
    x1 = int(min(w, math.ceil(pts[:, 0].max() + grow)))
    y1 = int(min(h, math.ceil(pts[:, 1].max() + grow)))
    return x0, y0, x1, y1


@dataclass(frozen=True)
class QualityLimits:
    """Thresholds for the quality flags."""

    max_residual_m: float = 0.003
    min_size_px: float = 12.0


def small_marker_parameters() -> cv2.aruco.DetectorParameters:
    """ArUco's detector set for small printed markers seen from a fixed camera (the robot's,
    and the fixed floor markers of vision/floor_markers.py)."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 3
    # small markers: accept ones whose perimeter is ~40 px in a 1280-wide frame
    params.minMarkerPerimeterRate = 0.02
    # the white quiet zone round the marker is a candidate square too, and on a marker 25 px
    # wide its corners lie within the default 0.125·perimeter of the marker's: the filter of
    # too-close candidates then kept the quiet zone and dropped the marker
    params.minMarkerDistanceRate = 0.03
    # ~4 px per cell: sample bits away from the cell boundaries a blur smears across
    params.perspectiveRemoveIgnoredMarginPerCell = 0.25
    return params


class MarkerDetector:
    """Finds one configured ArUco marker and turns it into a robot pose.

    Holds only configuration (the cv2 detector and the camera model); everything that
    changes from frame to frame — time, the previous detection, a search window — is passed
    in, so the same frame always gives the same answer.
    """

    def __init__(
        self,
        camera: CameraModel,
        spec: MarkerSpec = MarkerSpec(),
        quality_limits: QualityLimits = QualityLimits(),
        jump_limits: JumpLimits = JumpLimits(),
    ) -> None:
        self.camera = camera
        self.spec = spec
        self.quality_limits = quality_limits
        self.jump_limits = jump_limits
        dictionary = aruco_dictionary(spec.dictionary)
        self._cells_per_side = int(dictionary.markerSize) + 2
        params = small_marker_parameters()
        self._thorough = cv2.aruco.ArucoDetector(dictionary, params)
        # first one adaptive-threshold pass of 7 px instead of three (3, 13, 23): a window
        # near a cell's size (4–10 px here) finds the border's edges in nearly every frame
        # (the bits are read by Otsu on the warped marker, not from this threshold) at a
        # third of the cost; the three-window search runs only when that finds nothing
        params.adaptiveThreshWinSizeMin = 7
        params.adaptiveThreshWinSizeMax = 7
        self._fast = cv2.aruco.ArucoDetector(dictionary, params)
        # a whole-frame search first looks at half resolution, where contours are a quarter
        # as many (most of detectMarkers' time on a textured, noisy floor): what it finds,
        # read or not (2 px cells are often unreadable), is then searched for at full
        # resolution in a small window. Its corners are only a hint, so no refinement.
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        # the floor's grain and sensor noise make thousands of faint contours at the default
        # threshold offset of 7 grey levels; the marker's border is ~100 levels darker than
        # its quiet zone, so demanding more costs it nothing and the contours go
        params.adaptiveThreshConstant = _COARSE_THRESHOLD_OFFSET
        self._coarse = cv2.aruco.ArucoDetector(dictionary, params)

    def _find(self, gray: np.ndarray, offset: tuple[int, int]) -> list[np.ndarray]:
        for detector in (self._fast, self._thorough):
            found = self._find_with(detector, gray, offset)
            if found:
                return found
        return []

    def _find_with(
        self, detector: cv2.aruco.ArucoDetector, gray: np.ndarray, offset: tuple[int, int]
    ) -> list[np.ndarray]:
        corners, ids, _ = detector.detectMarkers(gray)
        if ids is None:
            return []
        found = []
        for c, i in zip(corners, ids.reshape(-1), strict=True):
            if int(i) == self.spec.marker_id:
                found.append(c.reshape(4, 2).astype(np.float64) + np.asarray(offset, float))
        return found

    def _find_in_frame(self, gray: np.ndarray) -> list[np.ndarray]:
        """The marker anywhere in the whole (grey) frame: half resolution first."""
        h, w = gray.shape[:2]
        small = cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        scale = np.array([w / (w // 2), h / (h // 2)])
        corners, ids, rejected = self._coarse.detectMarkers(small)
        ids = np.empty(0, int) if ids is None else ids.ravel()
        ours = [c for c, i in zip(corners, ids, strict=True) if int(i) == self.spec.marker_id]
        # unread candidates, biggest first: a marker at 2 px per cell often is one of them
        others = sorted(rejected, key=lambda c: -cv2.contourArea(c))[:_MAX_COARSE_CANDIDATES]
        found: list[np.ndarray] = []
        for c in ours:
            found += self._find_near(gray, (c.reshape(4, 2).astype(np.float64) + 0.5) * scale - 0.5)
        for c in others:
            hint = (c.reshape(4, 2).astype(np.float64) + 0.5) * scale - 0.5
            # once ours is found, an unread square matters only as a second marker with our
            # id (flagged as a duplicate): of a similar size and somewhere else
            if not found or any(_could_be_another(hint, f) for f in found):
                found += self._find_near(gray, hint)
        if found:
            return _unique(found)
        return self._find(gray, (0, 0))

    def _find_near(self, gray: np.ndarray, hint_px: np.ndarray) -> list[np.ndarray]:
        """The marker in a full-resolution window around a coarse candidate's corners."""
        h, w = gray.shape[:2]
        side = float(np.mean(np.linalg.norm(hint_px - np.roll(hint_px, -1, axis=0), axis=1)))
        grow = max(8.0, 0.5 * side)
        x0 = int(max(0, math.floor(hint_px[:, 0].min() - grow)))
        y0 = int(max(0, math.floor(hint_px[:, 1].min() - grow)))
        x1 = int(min(w, math.ceil(hint_px[:, 0].max() + grow)))
        y1 = int(min(h, math.ceil(hint_px[:, 1].max() + grow)))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return []
        return self._find_with(self._fast, gray[y0:y1, x0:x1], (x0, y0))

    def detect(
        self,
        image: np.ndarray,
        t_s: float,
        previous: MarkerDetection | None = None,
        roi: tuple[int, int, int, int] | None = None,
    ) -> MarkerDetection | None:
        """The marker in ``image`` (BGR or grey), or None if it is not seen.

        Parameters
        ----------
        image
            The frame; its size must be the camera model's.
        t_s
            The frame's capture time [s], stored in the detection.
        previous
            The last accepted detection, for the jump check (and, unless ``roi`` is given,
            nothing else: searching near it is the caller's choice via ``roi``).
        roi
            (x0, y0, x1, y1) window to search first, e.g. :func:`roi_around`; the full frame
            is searched when the marker is not found there.
        """
        h, w = image.shape[:2]
        if (w, h) != tuple(self.camera.image_size):
            raise ValueError(
                f"image is {w}x{h} but the camera model is "
                f"{self.camera.image_size[0]}x{self.camera.image_size[1]}"
            )
        found: list[np.ndarray] = []
        used_roi = False
        if roi is not None:
            x0, y0, x1, y1 = (int(v) for v in roi)
            x0, y0 = max(0, x0), max(0, y0)
            x1, y1 = min(w, x1), min(h, y1)
            if x1 - x0 >= 16 and y1 - y0 >= 16:
                # only the window goes grey: converting the whole frame costs as much as
                # searching the window
                found = self._find(_gray(image, (x0, y0, x1, y1)), (x0, y0))
                used_roi = bool(found)
        if not found:
            found = self._find_in_frame(_gray(image, (0, 0, w, h)))
        if not found:
            return None
        flags: set[str] = set()
        if len(found) > 1:
            # two markers with our id: take the bigger (nearer) and say so
            flags.add(FLAG_DUPLICATE_ID)
            found.sort(key=lambda c: -cv2.contourArea(c.astype(np.float32)))
        det = self._measure(image, found[0], t_s, used_roi, flags)
        if det is None:
            return None
        return det.with_flags(jump_flags(previous, det, self.jump_limits))

    def _measure(
        self,
        image: np.ndarray,
        corners_px: np.ndarray,
        t_s: float,
        used_roi: bool,
        flags: set[str],
    ) -> MarkerDetection | None:
        cam = self.camera
        h = self.spec.height_m
        # the refinement samples within a few pixels of the marker's edges (≤ 6 px profiles
        # plus interpolation): a grey crop with room to spare gives what the frame would
        ih, iw = image.shape[:2]
        box = (
            int(max(0, math.floor(corners_px[:, 0].min()) - _MEASURE_MARGIN_PX)),
            int(max(0, math.floor(corners_px[:, 1].min()) - _MEASURE_MARGIN_PX)),
            int(min(iw, math.ceil(corners_px[:, 0].max()) + _MEASURE_MARGIN_PX)),
            int(min(ih, math.ceil(corners_px[:, 1].max()) + _MEASURE_MARGIN_PX)),
        )
        norm = refine_corners_normalised(
            _gray(image, box), corners_px, cam, self._cells_per_side, origin_px=box[:2]
        )
        if norm is not None:
            corners_floor = _intersect_normalised(cam, norm, h)
            if not np.all(np.isfinite(corners_floor)):
                norm = None
        if norm is None:
            flags.add(FLAG_UNREFINED)
            corners_floor = cam.intersect_plane(corners_px, height_m=h)
            if not np.all(np.isfinite(corners_floor)):
                return None
        refined_px = cam.project(corners_floor)
        centre, theta, residual = fit_square(corners_floor[:, :2], self.spec.size_m)
        size_px = float(
            np.mean(np.linalg.norm(refined_px - np.roll(refined_px, -1, axis=0), axis=1))
        )
        if residual > self.quality_limits.max_residual_m:
            flags.add(FLAG_HIGH_RESIDUAL)
        if size_px < self.quality_limits.min_size_px:
            flags.add(FLAG_SMALL)
        refined_px.setflags(write=False)
        corners_floor.setflags(write=False)
        return MarkerDetection(
            marker_id=self.spec.marker_id,
            pose=robot_pose_from_marker(centre, theta, self.spec),
            centre_m=(float(centre[0]), float(centre[1])),
            marker_heading_rad=theta,
            corners_px=refined_px,
            corners_floor_m=corners_floor,
            quality=MarkerQuality(residual_m=residual, size_px=size_px),
            t_s=float(t_s),
            used_roi=used_roi,
            flags=frozenset(flags),
        )


def _gray(image: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """The grey window (x0, y0, x1, y1) of a BGR or grey image."""
    x0, y0, x1, y1 = box
    crop = image[y0:y1, x0:x1]
    return crop if crop.ndim == 2 else cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)


def _could_be_another(hint_px: np.ndarray, found_px: np.ndarray) -> bool:
    """Whether a candidate square could be a second marker beside one found already."""
    side = float(np.mean(np.linalg.norm(found_px - np.roll(found_px, -1, axis=0), axis=1)))
    hint_side = float(np.mean(np.linalg.norm(hint_px - np.roll(hint_px, -1, axis=0), axis=1)))
    apart = np.linalg.norm(hint_px.mean(axis=0) - found_px.mean(axis=0)) > 1.5 * side
    return bool(apart and 0.6 * side < hint_side < 1.7 * side)


def _unique(found: list[np.ndarray]) -> list[np.ndarray]:
    """Drop repeats: overlapping windows can find the same marker twice."""
    out: list[np.ndarray] = []
    for c in found:
        if all(np.abs(c.mean(axis=0) - o.mean(axis=0)).max() > 2.0 for o in out):
            out.append(c)
    return out


def _intersect_normalised(camera: CameraModel, xy: np.ndarray, height_m: float) -> np.ndarray:
    """Ideal normalised coordinates (N,2) → floor points (N,3) on the plane z = height_m."""
    d_cam = np.column_stack([xy, np.ones(len(xy))])
    dirs = d_cam @ camera.rotation  # row-wise Rᵀ d
    origin = camera.camera_centre_m
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (height_m - origin[2]) / dirs[:, 2]
    s[~(s > 0.0)] = np.nan
    pts = origin + s[:, None] * dirs
    pts[:, 2] = height_m
    pts[np.isnan(s)] = np.nan
    return pts
