"""Synthetic camera: renders the floor, the taped path, the robot and calibration boards
through a :class:`~wmrtrack.calibration.camera.CameraModel`, with exact ground truth.

Interface
---------
``SyntheticScene(camera, path_xy_m, marker=MarkerSpec(), tape=TapeSpec(),
degradation=Degradation(), seed=0, robot_body=True, floor_texture=True, body=BodySpec(),
floor_markers=())``

- ``floor_markers``: fixed :class:`FloorMarker` s taped on the floor, drawn into the static
  floor (``floor_marker_corners()`` gives their exact corners).

- ``render(pose, t_s, twist=None) -> (image BGR uint8, FrameTruth)``: the robot at ``pose``
  (None: no robot in view). With ``degradation.motion_blur`` and a ``twist`` the robot is
  averaged over poses integrated across the exposure, centred on ``t_s``.
- ``render_board(board, board_pose, t_s=0.0) -> (image, BoardTruth)``: a chessboard or
  ChArUco board (no robot) on the floor or in the air, see
  :mod:`wmrtrack.drivers.sim.synthetic_boards`.

``SyntheticCamera(scene, pose_at, fps=30.0, n_frames=...)`` is a ``FrameSource``: frame i is
taken at t_s = t0_s + i / fps with the robot at ``pose_at(t_s)``; ``Frame.truth`` holds the
:class:`FrameTruth`.

Conventions
-----------
- Floor frame: z up (see calibration/boards.py). Robot frame: origin at the axle midpoint
  P_o, x forward, y left, z up.
- Marker: flat, face up, at ``height_m``, its centre at ``offset_m`` in the robot frame and
  turned by ``yaw_rad``. Seen from above its top edge (ArUco corner 0 → 1) is at the
  robot's front and runs from the robot's left to its right, so corner 0 is front-left,
  1 front-right, 2 rear-right, 3 rear-left (:func:`marker_corners_robot`). ``size_m`` is the
  black square's side; a white quiet zone one cell wide surrounds it.
- The robot body is a box from the floor up to the marker plane, hiding the tape under it.

How it stays fast (1280×720 in a few ms, benchmarks/bench_renderer.py)
-----------------------------------------------------------------------
The floor, its texture and lighting, the tape, and the static brightness gain/gradient are
rendered once, and so is the floor's defocus blur. Per frame only the robot's region is
redrawn: its polygons, kept in the robot's frame, are moved in one call, projected exactly
(drivers/sim/render_raster.py) and filled 4× supersampled inside their bounding box. A
moving robot's motion-blur copies (4 or 8, from its image motion) are filled at half that on
interleaved sample grids, which together make the full grid, and the marker's box again at
the full supersampling (SyntheticScene._draw_objects says why). The blur is redone only
around the robot; the noise comes from a precomputed bank; the frame is the one full-size
array made per frame. JPEG, if asked for, costs what OpenCV costs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.fft

from wmrtrack.calibration.boards import BoardSpec, marker_bits
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import Pose, Twist
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.sim.render_raster import Rasteriser, clip_half_plane, split_rows, upsample
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, board_polygons, marker_polygons

_TEXEL_M = 0.004  # floor texture resolution [m]
_TEXTURE_SIZE = 1024  # texels per side of the (wrapping) floor texture tile
_COARSE_STEP_PX = 16  # floor coordinates are solved exactly on this grid, then interpolated
_MOTION_SUBFRAMES = 8  # at most this many sub-poses across an exposure
# a moving robot is drawn with a multiple of 4 sub-poses: each at half the supersampling, on
# four interleaved grids that together make the full one (SyntheticScene._draw_objects)
_SUBPOSE_GROUP = 4
# sub-poses are spaced so that no point of the robot moves farther than this between two
# (in the image): a robot moving 1 px during the exposure needs 3, not 7
_SUBPOSE_STEP_PX = 0.5
_NOTHING_DRAWN = (0, 0, 0, 0)  # an empty region (x0, y0, x1, y1)
_BOARD_SUPERSAMPLE = 8
_ROBOT_EDGE_STEP_PX = 8.0  # longest piece of a robot polygon's edge before the lens
_FIXED_ONE = 256  # one fine pixel in cv2.fillPoly's fixed point (shift=8)


@dataclass(frozen=True)
class TapeSpec:
    """Tape along the path centreline: width [m] and colour (BGR)."""

    width_m: float = 0.019
    colour_bgr: tuple[int, int, int] = (40, 40, 40)


@dataclass(frozen=True)
class FloorMarker:
    """A fixed ArUco marker lying flat on the floor, with a white quiet zone one cell wide.

    Its top edge (ArUco corner 0 → 1) faces ``yaw_rad`` from the floor's +x, as the robot's
    marker faces the robot's front; ``size_m`` is the black square's side.
    """

    marker_id: int
    centre_m: tuple[float, float]
    size_m: float = 0.08
    yaw_rad: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def corners_floor(self) -> np.ndarray:
        """The four corners (4, 3) on the floor, ArUco order."""
        spec = MarkerSpec(self.dictionary, self.marker_id, self.size_m, 0.0)
        pose = Pose(self.centre_m[0], self.centre_m[1], self.yaw_rad)
        return marker_corners_floor(spec, pose)


@dataclass(frozen=True)
class BodySpec:
    """The robot body box under the marker, in the robot frame [m]."""

    length_m: float = 0.24
    width_m: float = 0.20
    centre_m: tuple[float, float] = (0.0, 0.0)
    top_bgr: tuple[int, int, int] = (120, 95, 80)
    side_bgr: tuple[int, int, int] = (70, 55, 45)


@dataclass(frozen=True)
class Degradation:
    """Image degradations; all zero/off gives a clean, noise-free image.

    noise_sigma: Gaussian sensor noise [grey levels]; blur_px: defocus, Gaussian σ [px];
    motion_blur: average the robot over the exposure ``exposure_s`` [s]; gain: brightness
    factor; gradient: brightness change from the left to the right edge (0.3 = ±15 %);
    jpeg_quality: JPEG round trip at this quality, None for none.
    """

    noise_sigma: float = 0.0
    blur_px: float = 0.0
    motion_blur: bool = False
    exposure_s: float = 1.0 / 60.0
    gain: float = 1.0
    gradient: float = 0.0
    jpeg_quality: int | None = None


@dataclass(frozen=True)
class FrameTruth:
    """Exact ground truth of one rendered frame.

    ``marker_corners_px`` (4, 2) are the model's projections of the marker's corners in ArUco
    order; ``marker_visible`` says all four lie inside the image.
    """

    pose: Pose | None
    marker_corners_px: np.ndarray | None
    marker_corners_floor_m: np.ndarray | None
    marker_visible: bool
    path_centreline_m: np.ndarray | None
    t_s: float


@dataclass(frozen=True)
class BoardTruth:
    """Exact projections (N, 2) of a board's corners (its ``object_points()`` order)."""

    corners_px: np.ndarray
    object_points_m: np.ndarray
    in_image: np.ndarray  # (N,) bool
    pose: BoardPose = field(compare=False)


def robot_to_floor(pose: Pose, points_robot_m: np.ndarray) -> np.ndarray:
    """Robot-frame points (N, 3) → floor frame (N, 3) at ``pose``."""
    c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    p = np.asarray(points_robot_m, dtype=np.float64)
    out = np.empty_like(p)
    out[:, 0] = pose.x_m + c * p[:, 0] - s * p[:, 1]
    out[:, 1] = pose.y_m + s * p[:, 0] + c * p[:, 1]
    out[:, 2] = p[:, 2]
    return out


def marker_corners_robot(marker: MarkerSpec) -> np.ndarray:
    """The marker's four corners (4, 3) in the robot frame, ArUco order."""
    h = marker.size_m / 2.0
    local = np.array([[h, h], [h, -h], [-h, -h], [-h, h]])  # front-left, front-right, ...
    c, s = math.cos(marker.yaw_rad), math.sin(marker.yaw_rad)
    xy = local @ np.array([[c, s], [-s, c]]) + np.asarray(marker.offset_m)
    return np.column_stack([xy, np.full(4, marker.height_m)])


def marker_corners_floor(marker: MarkerSpec, pose: Pose) -> np.ndarray:
    """The marker's four corners (4, 3) in the floor frame at ``pose``, ArUco order."""
    return robot_to_floor(pose, marker_corners_robot(marker))


def _periodic_texture(rng: np.random.Generator, n: int) -> np.ndarray:
    """Floor albedo factor around 1: fine grain plus large blotches, seamless when tiled.

    Filtered in the Fourier domain so that it wraps without seams.
    """
    # a real field's spectrum is Hermitian: the half-spectrum transforms (rfft2) give the
    # same field as the full complex ones at half the cost
    f2 = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.rfftfreq(n)[None, :] ** 2

    def band(sigma_texels: float) -> np.ndarray:
        spectrum = scipy.fft.rfft2(rng.standard_normal((n, n)))
        gain = np.exp(-2.0 * (math.pi * sigma_texels) ** 2 * f2)
        field = scipy.fft.irfft2(spectrum * gain, s=(n, n))
        return field / field.std()

    return (1.0 + 0.05 * band(1.0) + 0.06 * band(40.0)).astype(np.float32)


def _resample_polyline(xy: np.ndarray, step_m: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, math.ceil(s[-1] / step_m) + 1)
    t = np.linspace(0.0, s[-1], n)
    # keep the original vertices so corners stay sharp
    t = np.union1d(t, s)
    return np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])


def strip_coverage(
    raster: Rasteriser, centreline_m: np.ndarray, width_m: float, shape: tuple[int, int]
) -> np.ndarray:
    """Area coverage (h, w) of a tape of ``width_m`` along ``centreline_m`` (N, 2) [m],
    filled by ``raster`` (see :func:`strip_outlines`)."""
    return raster.coverage(strip_outlines(raster, centreline_m, width_m), shape)


def strip_outlines(
    raster: Rasteriser, centreline_m: np.ndarray, width_m: float
) -> list[np.ndarray]:
    """Pixel outlines of a tape of ``width_m`` along ``centreline_m`` (N, 2) [m]: one quad
    per short piece of centreline, and round joins.

    The tape ends square, exactly at the centreline's ends: a round join near an end
    would stick out past it by up to half the tape's width, and the seam overlap there
    would lengthen it, so both stop short of the ends and the pieces near an end are
    clipped to the half-plane behind it.
    """
    path = _resample_polyline(np.asarray(centreline_m, np.float64), 0.01)
    # a vertex that falls on the resampling grid up to rounding comes out twice
    path = path[np.concatenate([[True], (np.diff(path, axis=0) != 0.0).any(axis=1)])]
    d = np.diff(path, axis=0)
    seg_len = np.linalg.norm(d, axis=1)
    tangent = d / seg_len[:, None]
    seg_n = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    s = np.concatenate([[0.0], np.cumsum(seg_len)])
    length = s[-1]
    half = width_m / 2.0
    # overlap neighbouring quads by up to 1 mm so the fill's inset leaves no seam between
    # them, but never past the path's ends
    ext_back = np.minimum(0.001, s[:-1])
    ext_fwd = np.minimum(0.001, length - s[1:])
    a = path[:-1] - tangent * ext_back[:, None]
    b = path[1:] + tangent * ext_fwd[:, None]
    pieces: list[tuple[np.ndarray, float]] = []  # (floor polygon (K, 2), arc position)
    for i in range(len(d)):
        n = seg_n[i] * half
        quad = np.array([a[i] - n, b[i] - n, b[i] + n, a[i] + n])
        pieces.append((quad, 0.5 * (s[i] + s[i + 1])))
    # round joins close the gaps at bends: a disc at every interior vertex that turns,
    # except within half a width of an end, where it would round the square end off
    ang = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
    disc = np.column_stack([np.cos(ang), np.sin(ang)]) * half
    turn = np.abs(tangent[:-1, 0] * tangent[1:, 1] - tangent[:-1, 1] * tangent[1:, 0])
    s_mid = s[1:-1]
    joins = (turn > 1e-3) & (s_mid > half) & (s_mid < length - half)
    for i in np.nonzero(joins)[0]:
        pieces.append((path[i + 1] + disc, s_mid[i]))
    # a quad near an end can still poke past it where the path bends: clip to the
    # half-planes behind the start and the end
    polys = []
    for poly, s_at in pieces:
        if s_at < 2 * half:
            poly = clip_half_plane(poly, (poly - path[0]) @ tangent[0])
        if s_at > length - 2 * half:
            poly = clip_half_plane(poly, (path[-1] - poly) @ tangent[-1])
        if len(poly) >= 3:
            polys.append(np.column_stack([poly, np.zeros(len(poly))]))
    return [o for o in raster.outlines_px(polys) if o is not None]


class SyntheticScene:
    """A fixed camera over a textured floor with a taped path; renders the robot on demand."""

    def __init__(
        self,
        camera: CameraModel,
        path_xy_m: np.ndarray | None = None,
        marker: MarkerSpec | None = None,
        tape: TapeSpec | None = None,
        degradation: Degradation | None = None,
        seed: int = 0,
        robot_body: bool = True,
        floor_texture: bool = True,
        body: BodySpec | None = None,
        supersample: int = 4,
        floor_markers: Sequence[FloorMarker] = (),
    ) -> None:
        self.camera = camera
        self.marker = marker or MarkerSpec()
        self.tape = tape or TapeSpec()
        self.degradation = degradation or Degradation()
        self.body = body or BodySpec()
        self.robot_body = robot_body
        self.seed = seed
        self.path_xy_m = None
        if path_xy_m is not None:
            path = np.asarray(path_xy_m, dtype=np.float64)
            if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
                raise ValueError(f"path_xy_m must be (N>=2, 2), got shape {path.shape}")
            self.path_xy_m = path
            self.path_xy_m.setflags(write=False)
        # the robot's edges bend through the lens by at most ~1e-3 px between vertices 8 px
        # apart (the default lens; 6e-5 px at the boards' 2 px), ten times below the fill's
        # own edge bias: a quarter of the vertices to project, inset and fill every frame
        self.raster = Rasteriser(camera, supersample=supersample, edge_step_px=_ROBOT_EDGE_STEP_PX)
        self._noise_field: tuple[np.ndarray, np.ndarray] | None = None
        self._blurred_background: np.ndarray | None = None
        self._scratch: np.ndarray | None = None  # the floor, drawn over and restored by render
        # boards and the tape are rendered once per image or scene, and their edges are what
        # calibration and path detection measure: finer
        self._board_raster = Rasteriser(camera, supersample=_BOARD_SUPERSAMPLE)
        w, h = camera.image_size
        self._rng = np.random.default_rng(seed)
        self._albedo = self._render_floor(floor_texture)
        self._light = self._brightness_map((h, w))
        self.floor_markers = tuple(floor_markers)
        for fm in self.floor_markers:
            # each on its own: one batch would fill their common bounding box, most of the
            # image, at the boards' 8× supersampling
            polys = marker_polygons(fm.dictionary, fm.marker_id, fm.corners_floor())
            self._draw_objects(self._albedo, [polys], self._board_raster, lit=False)
        self._background = self._apply_light(self._albedo, self._light)
        self._marker_polys_robot = marker_polygons(
            self.marker.dictionary, self.marker.marker_id, marker_corners_robot(self.marker)
        )
        marker_bits(self.marker.dictionary, self.marker.marker_id)  # validates id early
        self._robot_geometry()

    # ------------------------------------------------------------- static parts
    def _floor_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Floor (x, y) [m] of every pixel (float32 maps), NaN above the horizon."""
        cam = self.camera
        w, h = cam.image_size
        gx = np.arange(0, w + _COARSE_STEP_PX, _COARSE_STEP_PX, dtype=np.float64)
        gy = np.arange(0, h + _COARSE_STEP_PX, _COARSE_STEP_PX, dtype=np.float64)
        u, v = np.meshgrid(gx, gy)
        pts = cam.intersect_plane(np.column_stack([u.ravel(), v.ravel()]), 0.0)
        far = 50.0  # [m] pixels seeing the floor farther away than this are "sky"
        xy = pts[:, :2].reshape(len(gy), len(gx), 2)
        bad = ~np.isfinite(xy).all(axis=2) | (
            np.linalg.norm(xy - cam.camera_centre_m[:2], axis=2) > far
        )
        xy[bad] = np.nan
        # the coarse grid is exact; bilinear in between is far finer than a floor texel
        coarse = xy.astype(np.float32)
        map_x = np.broadcast_to(np.arange(w, dtype=np.float32) / _COARSE_STEP_PX, (h, w))
        map_y = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None] / _COARSE_STEP_PX, (h, w))
        fine = cv2.remap(
            coarse, np.ascontiguousarray(map_x), np.ascontiguousarray(map_y), cv2.INTER_LINEAR
        )
        return fine[..., 0], fine[..., 1]

    def _render_floor(self, textured: bool) -> np.ndarray:
        cam = self.camera
        w, h = cam.image_size
        fx, fy = self._floor_coordinates()
        sky = ~np.isfinite(fx)
        fx = np.where(sky, 0.0, fx).astype(np.float32)
        fy = np.where(sky, 0.0, fy).astype(np.float32)
        base = np.array([178.0, 186.0, 194.0], np.float32)
        shade = np.ones((h, w), np.float32)
        if textured:
            tex = _periodic_texture(self._rng, _TEXTURE_SIZE)
            shade *= cv2.remap(
                tex, fx / _TEXEL_M, fy / _TEXEL_M, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP
            )
        # scene lighting: a lamp beside the camera, brightest under it
        centre = cam.camera_centre_m
        r2 = (fx - centre[0] - 0.7) ** 2 + (fy - centre[1] - 0.4) ** 2
        shade *= 1.0 - 0.25 * np.minimum(r2 / (3.0 * centre[2]) ** 2, 1.0)
        img = shade[..., None] * base
        if self.path_xy_m is not None:
            alpha = self._tape_coverage((h, w))
            tape = shade[..., None] * np.asarray(self.tape.colour_bgr, np.float32)
            img = img * (1.0 - alpha[..., None]) + tape * alpha[..., None]
        img[sky] = (90.0, 90.0, 90.0)  # a wall, where the view rises above the floor
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)

    def _tape_coverage(self, shape: tuple[int, int]) -> np.ndarray:
        """Area coverage of the path's tape (see :func:`strip_coverage`)."""
        return strip_coverage(self._board_raster, self.path_xy_m, self.tape.width_m, shape)

    def _brightness_map(self, shape: tuple[int, int]) -> np.ndarray | None:
        g = self.degradation
        if g.gain == 1.0 and g.gradient == 0.0:
            return None
        h, w = shape
        ramp = np.linspace(-0.5, 0.5, w, dtype=np.float32) * g.gradient
        return np.broadcast_to((g.gain * (1.0 + ramp))[None, :, None], (h, w, 1))

    def _apply_light(self, img: np.ndarray, light: np.ndarray | None, x0: int = 0, y0: int = 0):
        if light is None:
            return img.copy()
        h, w = img.shape[:2]
        factor = light[y0 : y0 + h, x0 : x0 + w]
        return np.clip(img.astype(np.float32) * factor + 0.5, 0, 255).astype(np.uint8)

    # ------------------------------------------------------------- robot
    def robot_polygons(self, pose: Pose) -> list[tuple[np.ndarray, tuple]]:
        """The robot at ``pose`` as floor-frame polygons in paint order: the body's sides
        facing away from the camera first, then those facing it, its top, the marker."""
        moved = robot_to_floor(pose, self._robot_pts)
        pieces = split_rows(moved, self._robot_sizes)
        polys: list[tuple[np.ndarray, tuple]] = []
        if self.robot_body:
            b = self.body
            # a side faces the camera when its outward normal (horizontal, turned with the
            # robot) points towards the camera from the side's middle
            c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
            nx, ny = self._side_normals[:, 0], self._side_normals[:, 1]
            normals = np.column_stack([c * nx - s * ny, s * nx + c * ny])
            to_camera = self.camera.camera_centre_m[:2] - moved[self._side_mid_rows, :2]
            facing = np.einsum("ij,ij->i", normals, to_camera)
            for i in np.argsort(facing, kind="stable"):  # back faces first
                polys.append((pieces[i], b.side_bgr))
            polys.append((pieces[4], b.top_bgr))
            pieces = pieces[5:]
        polys += [(p, c) for p, (_, c) in zip(pieces, self._marker_polys_robot, strict=True)]
        return polys

    def _robot_geometry(self) -> None:
        """The robot's polygons in its own frame, once: every frame moves them all in one
        call (robot_polygons) instead of building them again."""
        parts: list[np.ndarray] = []
        if self.robot_body:
            b = self.body
            hl, hw = b.length_m / 2.0, b.width_m / 2.0
            cx, cy = b.centre_m
            foot = np.array(
                [[cx + hl, cy + hw], [cx + hl, cy - hw], [cx - hl, cy - hw], [cx - hl, cy + hw]]
            )
            bottom = np.column_stack([foot, np.zeros(4)])
            top = np.column_stack([foot, np.full(4, self.marker.height_m)])
            normals = []
            for i in range(4):
                j = (i + 1) % 4
                parts.append(np.array([bottom[i], bottom[j], top[j], top[i]]))
                out = (foot[i] + foot[j]) / 2.0 - np.array([cx, cy])
                normals.append(out / np.linalg.norm(out))
            parts.append(top)
            self._side_normals = np.array(normals)
            # the row of each side's middle: appended after all polygons (below)
        # where robot_polygons puts the marker's polygons: (first, count), the first its quiet zone
        self._marker_polys = (len(parts), len(self._marker_polys_robot))
        parts += [p for p, _ in self._marker_polys_robot]
        pts = np.concatenate(parts)
        # the polygons' lengths: the rows after them are the sides' middles (or none)
        self._robot_sizes = np.array([len(p) for p in parts])
        if self.robot_body:
            mids = np.array([p.mean(axis=0) for p in parts[:4]])
            self._side_mid_rows = np.arange(len(pts), len(pts) + 4)
            pts = np.vstack([pts, mids])
        self._robot_pts = pts

    def _truth(self, pose: Pose | None, t_s: float) -> FrameTruth:
        if pose is None:
            return FrameTruth(None, None, None, False, self.path_xy_m, t_s)
        corners_floor = marker_corners_floor(self.marker, pose)
        px = self.camera.project(corners_floor)
        w, h = self.camera.image_size
        visible = bool(
            np.isfinite(px).all()
            and (px[:, 0] >= 0).all()
            and (px[:, 0] <= w - 1).all()
            and (px[:, 1] >= 0).all()
            and (px[:, 1] <= h - 1).all()
        )
        return FrameTruth(pose, px, corners_floor, visible, self.path_xy_m, t_s)

    def render(
        self, pose: Pose | None, t_s: float = 0.0, twist: Twist | None = None
    ) -> tuple[np.ndarray, FrameTruth]:
        """The frame with the robot at ``pose`` (None: empty floor), and its ground truth."""
        # with a blur the frame is a new array anyway (see _blur): draw into a scratch copy
        # of the floor and put the floor back afterwards, instead of copying it every frame
        scratch = self.degradation.blur_px > 0
        if scratch and self._scratch is None:
            self._scratch = self._background.copy()
        img = self._scratch if scratch else self._background.copy()
        if pose is not None:
            poses = [pose]
            g = self.degradation
            if g.motion_blur and twist is not None:
                n = self._subpose_count(pose, twist, g.exposure_s)
                if n > 1:
                    poses = _exposure_poses(pose, twist, g.exposure_s, n)
            roi = self._draw_objects(
                img, [self.robot_polygons(p) for p in poses], detail=self._marker_polys
            )
        else:
            roi = _NOTHING_DRAWN
        out = self._degrade(img, t_s, roi)
        if scratch:
            x0, y0, x1, y1 = roi
            img[y0:y1, x0:x1] = self._background[y0:y1, x0:x1]
        return out, self._truth(pose, t_s)

    def _subpose_count(self, pose: Pose, twist: Twist, exposure_s: float) -> int:
        """Sub-poses for the motion blur: enough that the robot's image moves at most
        _SUBPOSE_STEP_PX between two, rounded up to a multiple of _SUBPOSE_GROUP (the
        interleaved grids need whole groups), at most _MOTION_SUBFRAMES (1: it does not
        move)."""
        ends = _exposure_poses(pose, twist, exposure_s, 2)
        # every vertex of the robot: the fastest in the image is one of them (a rigid motion)
        pts = self._robot_pts
        px = self.camera.project(np.vstack([robot_to_floor(p, pts) for p in ends]))
        move = np.linalg.norm(px[len(pts) :] - px[: len(pts)], axis=1)
        move = move[np.isfinite(move)]
        if not len(move):
            return _MOTION_SUBFRAMES
        steps = math.ceil(float(np.max(move)) / _SUBPOSE_STEP_PX)
        if not steps:
            return 1
        group = _SUBPOSE_GROUP
        return int(min(_MOTION_SUBFRAMES, group * math.ceil((steps + 1) / group)))

    def render_board(
        self, board: BoardSpec, pose: BoardPose, t_s: float = 0.0
    ) -> tuple[np.ndarray, BoardTruth]:
        """A calibration board at ``pose`` over the empty floor, and its exact corners."""
        img = self._background.copy()
        polys = [(pose.to_floor(p), c) for p, c in board_polygons(board)]
        roi = self._draw_objects(img, [polys], self._board_raster)
        obj = board.object_points()
        px = self.camera.project(pose.to_floor(obj))
        w, h = self.camera.image_size
        inside = (
            np.isfinite(px).all(axis=1)
            & (px[:, 0] >= 0)
            & (px[:, 0] <= w - 1)
            & (px[:, 1] >= 0)
            & (px[:, 1] <= h - 1)
        )
        return self._degrade(img, t_s, roi), BoardTruth(px, obj, inside, pose)

    def floor_marker_corners(self) -> dict[int, np.ndarray]:
        """The floor markers' exact corners: id → (4, 2) [px], ArUco order."""
        return {fm.marker_id: self.camera.project(fm.corners_floor()) for fm in self.floor_markers}

    def _draw_objects(
        self,
        img: np.ndarray,
        polygon_sets: list[list],
        raster: Rasteriser | None = None,
        lit: bool = True,
        detail: tuple[int, int] | None = None,
    ) -> tuple[int, int, int, int]:
        """Paint one object (or its motion-blur copies, averaged) over the albedo; the
        region (x0, y0, x1, y1) painted over (empty when nothing was). ``lit=False`` leaves
        out the brightness map: for painting into the albedo itself.

        Motion-blur copies are drawn at half the supersampling each, on sample grids offset
        by a quarter of a fine pixel in a 2×2 pattern (:func:`_interleaved_offsets`): four
        copies together sample each pixel at the full grid's points, at a quarter of the
        fill and resampling cost. cv2.fillPoly is not exact point sampling, though (its
        outline rule depends on the edge's slant, by up to ~0.2 fine px), so on the half
        grid single rows of an edge scatter twice as far; the marker's measured pose error
        doubled that way (0.04 → 0.07 mm). ``detail`` = (first, count) names the marker's
        polygons in each set, the first its quiet zone, which holds the rest: inside the
        quiet zone's box every copy is drawn again at the full supersampling, so the edges
        vision measures are drawn as a still robot's are, and only the body's outline,
        which nothing measures, comes from the half grids (which leave the marker out).
        """
        raster = raster or self.raster
        # every polygon of every sub-pose through the camera in one batch
        flat = raster.outlines_px([p for polys in polygon_sets for p, _ in polys])
        groups: list[list[tuple[np.ndarray, tuple, int]]] = []
        k = 0
        for polys in polygon_sets:
            part = flat[k : k + len(polys)]
            groups.append(
                [
                    (o, c, i)
                    for i, (o, (_, c)) in enumerate(zip(part, polys, strict=True))
                    if o is not None
                ]
            )
            k += len(polys)
        visible = [o for group in groups for o, _, _ in group]
        box = self._box(raster.bounds([np.concatenate(visible)] if visible else []), img.shape)
        if box is None:
            return _NOTHING_DRAWN
        ss = raster.supersample
        if len(groups) == 1 or ss % 2:
            region = self._fill_average(raster, _drop_index(groups), box, ss, [(0.0, 0.0)])
        else:
            first, count = detail if detail is not None else (-1, 0)
            quiet = [o for group in groups for o, _, i in group if i == first]
            inner = self._box(raster.bounds([np.concatenate(quiet)] if quiet else []), img.shape)
            body = groups
            if inner is not None:
                body = [[e for e in group if not first <= e[2] < first + count] for group in groups]
            offsets = _interleaved_offsets(ss)
            region = self._fill_average(raster, _drop_index(body), box, ss // 2, offsets)
            if inner is not None:
                ix0, iy0, ix1, iy1 = inner
                near = [[e for e in group if _overlaps(e[0], inner)] for group in groups]
                x0, y0 = box[:2]
                region[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = self._fill_average(
                    raster, _drop_index(near), inner, ss, [(0.0, 0.0)]
                )
        x0, y0, x1, y1 = box
        img[y0:y1, x0:x1] = self._apply_light(region, self._light if lit else None, x0, y0)
        return box

    @staticmethod
    def _box(
        bounds: tuple[int, int, int, int] | None, shape: tuple[int, ...]
    ) -> tuple[int, int, int, int] | None:
        """``bounds`` grown by a pixel and clipped to the image; None if nothing is left."""
        if bounds is None:
            return None
        h, w = shape[:2]
        x0, y0 = max(0, bounds[0] - 1), max(0, bounds[1] - 1)
        x1, y1 = min(w, bounds[2] + 1), min(h, bounds[3] + 1)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def _fill_average(
        self,
        raster: Rasteriser,
        groups: list[list[tuple[np.ndarray, tuple]]],
        box: tuple[int, int, int, int],
        ss: int,
        offsets: list[tuple[float, float]],
    ) -> np.ndarray:
        """The albedo in ``box`` with each group of (outline, colour) painted over it at
        ``ss``× supersampling, group i on a sample grid shifted by offsets[i % len], and
        the groups averaged (uint8)."""
        x0, y0, x1, y1 = box
        fine0 = upsample(self._albedo[y0:y1, x0:x1], ss)
        fine_all = raster.fine_outlines([o for g in groups for o, _ in g], (x0, y0), ss)
        size = (x1 - x0, y1 - y0)
        # the copies are summed on the fine grid and resampled once: the area average is
        # linear, and one 16-bit resample costs what one 8-bit one does, where an add is a
        # quarter of that (the marker's four copies at 4x: 1.0 -> 0.4 ms a frame)
        acc = None if len(groups) == 1 else np.zeros(fine0.shape, np.uint16)
        fine = np.empty_like(fine0)
        k = 0
        for i, group in enumerate(groups):
            # a grid offset is a whole number of fixed-point units (¼ fine px = 64)
            dx, dy = offsets[i % len(offsets)]
            shift = np.array([round(dx * ss * _FIXED_ONE), round(dy * ss * _FIXED_ONE)], np.int32)
            np.copyto(fine, fine0)
            for pts, (_, colour) in zip(fine_all[k : k + len(group)], group, strict=True):
                cv2.fillPoly(fine, [pts - shift], colour, cv2.LINE_8, 8)
            k += len(group)
            if acc is None:
                return cv2.resize(fine, size, interpolation=cv2.INTER_AREA)
            np.add(acc, fine, out=acc)
        n = len(groups)
        mean_sum = cv2.resize(acc, size, interpolation=cv2.INTER_AREA)
        return ((mean_sum + n // 2) // n).astype(np.uint8)

    # ------------------------------------------------------------- degradations
    def _noise_for(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Sensor noise for the frame at ``t_s``: a seeded window into a precomputed bank,
        as its positive and negative parts (uint8 each, one of them 0 at every pixel).

        Drawing 2.7 M Gaussian samples costs ~10 ms a frame; a window at a random offset into
        a bank a third longer than the image is as random to a detector (each frame's values
        are i.i.d. N(0, σ²) wherever the window starts), for the cost of a view. The bank is
        flat, so a window is one contiguous run of memory, and small enough (2 × 3.7 MB at
        1280×720) to stay in cache; the offsets are as many as the image has pixels. The
        window depends only on (seed, t_s), so a frame is the same however it is reached.
        Adding the two parts with saturation (uint8 SIMD) gives exactly clip(img + noise)
        at a fraction of the cost of a mixed uint8 + int16 add.
        """
        h, w = self.camera.height, self.camera.width
        n = h * w * 3
        if self._noise_field is None:
            rng = np.random.default_rng(self.seed + 7919)
            bank = rng.standard_normal(n + h * w, dtype=np.float32) * self.degradation.noise_sigma
            bank = np.clip(np.round(bank), -255, 255)
            self._noise_field = (
                np.maximum(bank, 0).astype(np.uint8),
                np.maximum(-bank, 0).astype(np.uint8),
            )
        start = _mix64(self.seed, round(t_s * 1e6)) % (h * w + 1)
        pos, neg = self._noise_field
        return (
            pos[start : start + n].reshape(h, w, 3),
            neg[start : start + n].reshape(h, w, 3),
        )

    def _blur(
        self, img: np.ndarray, roi: tuple[int, int, int, int] | None
    ) -> tuple[np.ndarray, tuple[int, int, np.ndarray] | None]:
        """The defocus blur of ``img``, which is the background except inside ``roi``
        (None: anywhere), as (base, patch): the frame is ``base`` with the patch
        (x0, y0, pixels) pasted over it. With a ``roi`` the base is the kept blurred
        background, shared between frames and never to be written to; only the region the
        drawing can reach through the kernel is blurred again, from pixels a kernel radius
        around it, so every pixel comes out as a whole-image blur gives it (OpenCV's 8-bit
        kernel reaches 3σ; the margin here is wider)."""
        sigma = self.degradation.blur_px
        if roi is None:
            return cv2.GaussianBlur(img, (0, 0), sigma), None
        if self._blurred_background is None:
            self._blurred_background = cv2.GaussianBlur(self._background, (0, 0), sigma)
        x0, y0, x1, y1 = roi
        if x1 <= x0 or y1 <= y0:
            return self._blurred_background, None
        h, w = img.shape[:2]
        r = math.ceil(4.0 * sigma) + 2
        ax0, ay0, ax1, ay1 = max(0, x0 - r), max(0, y0 - r), min(w, x1 + r), min(h, y1 + r)
        bx0, by0, bx1, by1 = max(0, ax0 - r), max(0, ay0 - r), min(w, ax1 + r), min(h, ay1 + r)
        part = cv2.GaussianBlur(img[by0:by1, bx0:bx1], (0, 0), sigma)
        return self._blurred_background, (
            ax0,
            ay0,
            part[ay0 - by0 : ay1 - by0, ax0 - bx0 : ax1 - bx0],
        )

    def _degrade(
        self, img: np.ndarray, t_s: float, roi: tuple[int, int, int, int] | None = None
    ) -> np.ndarray:
        """The frame as the camera delivers it: blur, noise, JPEG, each if asked for.

        A full-size array is the costliest thing here (a fresh one costs ~1 ms in page
        faults and cache misses, several times the arithmetic): with blur and noise the
        frame is made by the noise's add straight from the shared blurred background,
        the robot's patch added on top, and nothing else full-size is allocated.
        """
        g = self.degradation
        patch = None
        if g.blur_px > 0:
            img, patch = self._blur(img, roi)
        if g.noise_sigma > 0:
            pos, neg = self._noise_for(t_s)
            out = cv2.add(img, pos)
            if patch is not None:
                x0, y0, part = patch
                ph, pw = part.shape[:2]
                window = (slice(y0, y0 + ph), slice(x0, x0 + pw))
                out[window] = cv2.add(part, pos[window])
            cv2.subtract(out, neg, dst=out)
        elif patch is not None or img is self._blurred_background:
            out = img.copy()
            if patch is not None:
                x0, y0, part = patch
                out[y0 : y0 + part.shape[0], x0 : x0 + part.shape[1]] = part
        else:
            out = img
        if g.jpeg_quality is not None:
            _ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(g.jpeg_quality)])
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return out


def _drop_index(groups: list[list[tuple]]) -> list[list[tuple[np.ndarray, tuple]]]:
    return [[(o, c) for o, c, _ in group] for group in groups]


def _overlaps(outline_px: np.ndarray, box: tuple[int, int, int, int]) -> bool:
    """Whether an outline's bounding box meets the pixel box (x0, y0, x1, y1)."""
    lo, hi = outline_px.min(axis=0), outline_px.max(axis=0)
    return bool(lo[0] < box[2] and hi[0] + 1 > box[0] and lo[1] < box[3] and hi[1] + 1 > box[1])


def _mix64(*values: int) -> int:
    """A well-mixed 64-bit hash of integers (SplitMix64's finaliser, chained): the noise
    window's offset for a frame. Seeding a numpy Generator for it cost ~0.1 ms a frame."""
    mask = (1 << 64) - 1
    z = 0x9E3779B97F4A7C15
    for v in values:
        z = (z ^ (v & mask)) * 0xBF58476D1CE4E5B9 & mask
        z = (z ^ (z >> 27)) * 0x94D049BB133111EB & mask
        z ^= z >> 31
    return z


def _interleaved_offsets(supersample: int) -> list[tuple[float, float]]:
    """Shifts [px] of four half-resolution sample grids that together make the grid of
    ``supersample``: the half grid samples at (j + ½)·2/S − ½ within a pixel, the full one at
    (i + ½)/S − ½, and ±1/(2S) moves the first onto the even and the odd i. Ordered so that
    consecutive sub-poses sit diagonally apart (no drift of the sampling along the motion).
    """
    d = 0.5 / supersample
    return [(-d, -d), (d, d), (d, -d), (-d, d)]


def _exposure_poses(pose: Pose, twist: Twist, exposure_s: float, n: int) -> list[Pose]:
    """Poses across an exposure centred on ``pose``, moving with a constant ``twist``."""
    out = []
    for dt in np.linspace(-exposure_s / 2.0, exposure_s / 2.0, n):
        dphi = twist.omega_radps * dt
        heading = pose.heading_rad + dphi
        mid = pose.heading_rad + dphi / 2.0  # midpoint rule along the arc
        dist = twist.v_mps * dt
        out.append(Pose(pose.x_m + dist * math.cos(mid), pose.y_m + dist * math.sin(mid), heading))
    return out


class SyntheticCamera:
    """A ``FrameSource`` over a :class:`SyntheticScene` and a pose trajectory.

    ``pose_at(t_s)`` gives the robot's pose (or None) at time t_s; frame i is at
    ``t0_s + i / fps``. The source ends after ``n_frames`` frames (None: never).
    """

    def __init__(
        self,
        scene: SyntheticScene,
        pose_at: Callable[[float], Pose | None],
        fps: float = 30.0,
        n_frames: int | None = None,
        t0_s: float = 0.0,
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.scene = scene
        self.pose_at = pose_at
        self.fps = fps
        self.n_frames = n_frames
        self.t0_s = t0_s
        self._index = 0
        self._closed = False

    def read(self) -> Frame | None:
        if self._closed or (self.n_frames is not None and self._index >= self.n_frames):
            return None
        t_s = self.t0_s + self._index / self.fps
        pose = self.pose_at(t_s)
        twist = None
        if pose is not None and self.scene.degradation.motion_blur:
            twist = _twist_between(self.pose_at(t_s - 1e-3), self.pose_at(t_s + 1e-3), 2e-3)
        image, truth = self.scene.render(pose, t_s, twist)
        frame = Frame(image=image, t_s=t_s, index=self._index, truth=truth)
        self._index += 1
        return frame

    def close(self) -> None:
        self._closed = True


def _twist_between(a: Pose | None, b: Pose | None, dt_s: float) -> Twist | None:
    if a is None or b is None:
        return None
    dx, dy = b.x_m - a.x_m, b.y_m - a.y_m
    heading = (a.heading_rad + b.heading_rad) / 2.0
    v = (dx * math.cos(heading) + dy * math.sin(heading)) / dt_s
    dphi = math.remainder(b.heading_rad - a.heading_rad, 2 * math.pi)
    return Twist(v, dphi / dt_s)
