"""Real-floor scenes for the path detector: named single frames with exact truth (issue 12).

Each scene is one 1280×720 frame of the default synthetic camera (``[synthetic]`` in
data/default.toml) over a floor that is harder than the plain renderer's: planks with dark
seams, tiles with grout, concrete, carpet; shadows, glare, low light, vignetting; coloured,
light or worn tape; a cable, distractor tape, a hand over the marker, a Y, crossings. The
truth is geometric, not measured: the centreline the tape was drawn along, every other
tape's centreline, and the pixels that the robot's body (and a hand) hide.

Interface
---------
- ``SCENE_NAMES``: the catalogue, in a fixed order; ``SPECS[name]`` its description
  (``what``, ``expectation``, the floor, lighting, strips).
- ``floor_scene(name) -> FloorScene`` (cached): the rendered frame and its truth.
- ``default_camera()``, ``paper_path()``, ``curvy_path()``: the camera and the two paths
  the scenes use (tests check that camera and paper path equal the app's defaults).

How a scene is drawn
--------------------
:class:`FloorRenderer` is a :class:`SyntheticScene` whose static floor (the albedo the robot
is painted over) is replaced: a floor pattern (analytic seams and grout, anti-aliased over
each pixel's footprint; seamless noise textures), then every tape strip in paint order by
exact area coverage (:func:`strip_coverage`), worn patches and gaps cut out of a strip's
coverage, then static lighting (the lamp of the plain renderer, shadows) multiplying it all.
Vignetting and gain are the renderer's brightness map; glare is added before noise. A hand
is extra polygons at a height above the marker, painted after the robot. The default
:class:`SyntheticScene` is untouched by any of this.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cache

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.path import Arc, Line, ReferencePath
from wmrtrack.control.types import Pose
from wmrtrack.drivers.sim.render_raster import Rasteriser
from wmrtrack.drivers.sim.synthetic_camera import (
    BodySpec,
    Degradation,
    FrameTruth,
    SyntheticScene,
    TapeSpec,
    strip_outlines,
)

TAPE_WIDTH_M = 0.019
BLACK_TAPE = (40, 40, 40)
RED_TAPE = (45, 45, 190)
SKIN = (125, 155, 205)
MILD = dict(noise_sigma=2.0, blur_px=0.6)  # the default [synthetic] degradation


# ------------------------------------------------------------------ camera and paths
def default_camera() -> CameraModel:
    """The ``[synthetic]`` camera of data/default.toml (app/sim/camera.py builds the same)."""
    return CameraModel.looking_at(
        (0.65, 0.35, 2.0),
        tilt_rad=math.radians(8.5),
        yaw_rad=math.radians(90.0),
        focal_px=1100.0,
        image_size=(1280, 720),
        dist_coeffs=(-0.12, 0.03, 0.0, 0.0, 0.0),
    )


def paper_path() -> ReferencePath:
    """data/scenarios/paper.toml: 0.5 m straight, then a 180° left arc of 0.27 m."""
    return ReferencePath.from_segments((0.28, 0.40), 0.0, [Line(0.5), Arc(0.27, math.pi)])


def curvy_path() -> ReferencePath:
    """A second, curvier path, 1.85 m: arcs of 15–17 cm radius either side of a 46 cm
    straight, where the scenes' robot stands mid-path (the tape it hides is straight, so a
    bridge under it is exact and every figure measures the floor, not the bridge)."""
    return ReferencePath.from_segments(
        (-0.10, 0.25),
        0.0,
        [
            Line(0.15),
            Arc(0.15, math.radians(120)),
            Line(0.46),
            Arc(0.17, math.radians(-165)),
            Arc(0.15, math.radians(120)),
            Line(0.12),
        ],
    )


CURVY_MID_S = 0.15 + 0.15 * math.radians(120) + 0.23  # the middle of the straight


def _pts(path: ReferencePath) -> np.ndarray:
    return np.asarray(path.points_m, dtype=np.float64)


def _pose_on(path: ReferencePath, s_m: float) -> Pose:
    p = path.at(s_m)
    return Pose(p.x_m, p.y_m, p.heading_rad)


def _segment(a: tuple[float, float], b: tuple[float, float], n: int = 50) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1.0 - t) * np.asarray(a, np.float64) + t * np.asarray(b, np.float64)


def _offset_piece(path: ReferencePath, s0: float, s1: float, normal_m: float) -> np.ndarray:
    """A piece of ``path`` between arc lengths s0..s1, shifted sideways by ``normal_m``."""
    out = []
    for s in np.linspace(s0, s1, max(2, int((s1 - s0) / 0.005) + 1)):
        p = path.at(float(s))
        out.append(
            (p.x_m - normal_m * math.sin(p.heading_rad), p.y_m + normal_m * math.cos(p.heading_rad))
        )
    return np.array(out)


def _stub(path: ReferencePath, s: float, gap_m: float, length_m: float, side: float = 1.0):
    """A straight piece perpendicular to ``path`` at ``s``, starting ``gap_m`` off its edge."""
    p = path.at(s)
    n = np.array([-math.sin(p.heading_rad), math.cos(p.heading_rad)]) * side
    a = np.array([p.x_m, p.y_m]) + n * (TAPE_WIDTH_M / 2 + gap_m)
    return _segment(tuple(a), tuple(a + n * length_m))


def _pixel_of(x_m: float, y_m: float) -> tuple[float, float]:
    px = default_camera().project(np.array([[x_m, y_m, 0.0]]))[0]
    return float(px[0]), float(px[1])


def _y_arm(side: float) -> ReferencePath:
    """The Y's stem (from the paper path's start) and one of its arms."""
    return ReferencePath.from_segments(
        (0.28, 0.40), 0.0, [Line(0.35), Arc(0.30, side * math.radians(50)), Line(0.25)]
    )


def _y_stem_samples() -> int:
    """Samples of :func:`_y_arm` up to the end of the stem (the other arm starts there)."""
    return int(np.searchsorted(np.linalg.norm(_pts(_y_arm(1.0)) - (0.28, 0.40), axis=1), 0.35))


def _loop_path() -> ReferencePath:
    """60 cm straight, a 270° left loop, then down across the straight at 90°."""
    return ReferencePath.from_segments(
        (0.0, 0.35), 0.0, [Line(0.60), Arc(0.22, math.radians(270)), Line(0.45)]
    )


# ------------------------------------------------------------------ scene description
@dataclass(frozen=True)
class Strip:
    """A strip lying on the floor: tape, or a cable (``is_tape`` False).

    ``gaps_m``: arc-length intervals where the tape is missing (torn off); ``patches``:
    (arc position [m], sideways offset [m], radius [m]) discs where it is worn light.
    """

    centreline_m: np.ndarray
    width_m: float = TAPE_WIDTH_M
    colour_bgr: tuple[int, int, int] = BLACK_TAPE
    is_tape: bool = True
    gaps_m: tuple[tuple[float, float], ...] = ()
    patches: tuple[tuple[float, float, float], ...] = ()
    wear_strength: float = 0.75  # how far a patch goes towards the floor (1: bare floor)


@dataclass(frozen=True)
class Floor:
    """The floor: ``kind`` in plain, wood, tiles, concrete, carpet; ``colour_bgr`` its mean."""

    kind: str = "plain"
    colour_bgr: tuple[float, float, float] = (178.0, 186.0, 194.0)


@dataclass(frozen=True)
class Lighting:
    """Static lighting over the floor and image effects.

    robot_shadow: depth (0..1) of a soft shadow of the body, cast away from the lamp;
    band: (point a, point b, half width [m], depth) of a hard-edged shadow band along a–b;
    glare: (u, v, sigma [px], grey levels added at the peak); vignette: brightness lost in
    the image corners (0.4 = 40 %).
    """

    robot_shadow: float = 0.0
    band: tuple[tuple[float, float], tuple[float, float], float, float] | None = None
    glare: tuple[float, float, float, float] | None = None
    vignette: float = 0.0


@dataclass(frozen=True)
class Hand:
    """A hand (palm and fingers, ~8 × 18 cm) flat at ``height_m``, its palm centred on the
    robot-frame point ``centre_m``, fingers pointing at ``yaw_rad`` in the robot frame."""

    height_m: float = 0.19
    centre_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 2.3
    colour_bgr: tuple[int, int, int] = SKIN


@dataclass(frozen=True)
class SceneSpec:
    name: str
    what: str
    expectation: str  # "path", "no_path" or "ambiguous"
    path: np.ndarray | None  # centreline of the path tape (N, 2) [m]
    pose: Pose | None
    others: tuple[Strip, ...] = ()  # every other strip, tape or not, in paint order
    path_colour: tuple[int, int, int] = BLACK_TAPE
    path_gaps_m: tuple[tuple[float, float], ...] = ()
    path_patches: tuple[tuple[float, float, float], ...] = ()
    floor: Floor = field(default_factory=Floor)
    lighting: Lighting = field(default_factory=Lighting)
    degradation: Degradation = field(default_factory=lambda: Degradation(**MILD))
    body: BodySpec = field(default_factory=BodySpec)
    hand: Hand | None = None
    start_xy_m: tuple[float, float] | None = None  # None: the pose rounded to 1 cm
    seed: int = 0


@dataclass(frozen=True)
class FloorScene:
    """One rendered scene and its truth."""

    name: str
    what: str
    expectation: str
    image: np.ndarray  # BGR uint8 (720, 1280, 3)
    camera: CameraModel
    pose: Pose | None  # the robot (axle midpoint), None: no robot
    start_xy_m: tuple[float, float]  # what a user would give as the start when the marker is hidden
    path_m: np.ndarray | None  # true centreline of the path tape (N, 2), None: no path
    other_tapes_m: tuple[np.ndarray, ...]  # true centrelines of every other tape piece
    tape_width_m: float
    marker_detectable: bool  # the marker is in view and nothing covers it
    hidden_px: np.ndarray  # (h, w) bool: under the robot body's (or a hand's) silhouette
    truth: FrameTruth
    render_s: float

    def all_tapes_m(self) -> tuple[np.ndarray, ...]:
        return ((self.path_m,) if self.path_m is not None else ()) + self.other_tapes_m


def _coverage(raster: Rasteriser, outlines: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """:meth:`Rasteriser.coverage`, filled only inside the outlines' bounding box."""
    h, w = shape
    out = np.zeros((h, w), np.float32)
    box = raster.bounds(outlines)
    if box is None:
        return out
    x0, y0 = max(0, box[0] - 1), max(0, box[1] - 1)
    x1, y1 = min(w, box[2] + 1), min(h, box[3] + 1)
    if x1 <= x0 or y1 <= y0:
        return out
    ss = raster.supersample
    fine = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.uint8)
    for pts in raster.fine_outlines(outlines, (x0, y0)):
        cv2.fillPoly(fine, [pts], 255, cv2.LINE_8, 8)
    small = cv2.resize(fine, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    out[y0:y1, x0:x1] = small.astype(np.float32) / 255.0
    return out


def strip_coverage(raster: Rasteriser, centreline_m, width_m: float, shape) -> np.ndarray:
    """Area coverage (h, w) of a strip, as the renderer's tape (its outlines, its filling)."""
    return _coverage(raster, strip_outlines(raster, centreline_m, width_m), shape)


# ------------------------------------------------------------------ textures
def _noise_tile(rng: np.random.Generator, n: int, sigma_texels: float) -> np.ndarray:
    """Seamless Gaussian-filtered noise (n × n, unit std), wraps without seams."""
    f = np.fft.fftfreq(n)
    f2 = f[:, None] ** 2 + f[None, :] ** 2
    spectrum = np.fft.fft2(rng.standard_normal((n, n)))
    out = np.fft.ifft2(spectrum * np.exp(-2.0 * (math.pi * sigma_texels) ** 2 * f2)).real
    return (out / out.std()).astype(np.float32)


def _sample(tile: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``tile`` at texel coordinates (u, v), wrapping."""
    return cv2.remap(tile, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def _line_cover(d: np.ndarray, half_w: float, pix: np.ndarray) -> np.ndarray:
    """Coverage of a pixel of footprint ``pix`` [m] by a line of half width ``half_w`` at
    distance ``d`` [m] from the pixel's centre (box filter)."""
    lo = np.maximum(d - half_w, -pix / 2)
    hi = np.minimum(d + half_w, pix / 2)
    return np.clip((hi - lo) / pix, 0.0, 1.0)


def _hash01(*keys: np.ndarray) -> np.ndarray:
    """A per-cell pseudo-random number in [0, 1) from integer cell indices."""
    h = np.zeros_like(keys[0], dtype=np.int64)
    for i, k in enumerate(keys):
        h = h * 1_000_003 + k.astype(np.int64) * (7919 + 104_729 * i)
    h = (h ^ (h >> 13)) * 0x5BD1E995
    h = h ^ (h >> 15)
    return ((h & 0xFFFFFF).astype(np.float32)) / float(1 << 24)


def _floor_albedo(kind: str, fx, fy, pix, rng) -> tuple[np.ndarray, np.ndarray | None]:
    """(factor (h, w) around 1, seam colour factor or None): the floor pattern."""
    if kind == "plain":
        return 1.0 + 0.05 * _sample(_noise_tile(rng, 1024, 1.0), fx / 0.004, fy / 0.004), None
    if kind == "wood":
        plank_w = 0.125
        j = np.floor(fy / plank_w)
        length = 1.1
        shift = _hash01(j) * length
        k = np.floor((fx + shift) / length)
        tone = 1.0 + 0.16 * (_hash01(j, k) - 0.5)
        grain_tile = _noise_tile(rng, 512, 2.0)
        # streaks along the planks: the tile stretched 20× along x, a different place per plank
        grain = _sample(grain_tile, fx / 0.03 + 97.0 * j, fy / 0.0015 + 31.0 * k)
        fine = _sample(_noise_tile(rng, 512, 0.7), fx / 0.002, fy / 0.002)
        factor = tone * (1.0 + 0.07 * grain + 0.02 * fine)
        d_side = np.abs(fy - np.round(fy / plank_w) * plank_w)
        xs = fx + shift
        d_end = np.abs(xs - np.round(xs / length) * length)
        seam = np.maximum(_line_cover(d_side, 0.0008, pix), _line_cover(d_end, 0.0008, pix))
        return factor, seam
    if kind == "tiles":
        pitch = 0.30
        i, j = np.floor((fx + 0.07) / pitch), np.floor((fy + 0.11) / pitch)
        tone = 1.0 + 0.06 * (_hash01(i, j) - 0.5)
        speck = _sample(_noise_tile(rng, 1024, 0.6), fx / 0.002, fy / 0.002)
        factor = tone * (1.0 + 0.025 * speck)
        ux, uy = fx + 0.07, fy + 0.11
        dx = np.abs(ux - np.round(ux / pitch) * pitch)
        dy = np.abs(uy - np.round(uy / pitch) * pitch)
        seam = np.maximum(_line_cover(dx, 0.002, pix), _line_cover(dy, 0.002, pix))
        return factor, seam
    if kind == "concrete":
        big = _sample(_noise_tile(rng, 512, 30.0), fx / 0.004, fy / 0.004)
        mid = _sample(_noise_tile(rng, 512, 4.0), fx / 0.004, fy / 0.004)
        fine = _sample(_noise_tile(rng, 1024, 0.6), fx / 0.0015, fy / 0.0015)
        pits = _sample(_noise_tile(rng, 1024, 0.8), fx / 0.002, fy / 0.002)
        factor = 1.0 + 0.10 * big + 0.05 * mid + 0.04 * fine - 0.25 * np.clip(pits - 2.6, 0, 1)
        return factor, None
    if kind == "carpet":
        fibre = _sample(_noise_tile(rng, 1024, 0.5), fx / 0.0012, fy / 0.0012)
        tuft = _sample(_noise_tile(rng, 512, 2.0), fx / 0.003, fy / 0.003)
        big = _sample(_noise_tile(rng, 512, 25.0), fx / 0.004, fy / 0.004)
        return 1.0 + 0.13 * fibre + 0.08 * tuft + 0.05 * big, None
    raise ValueError(f"unknown floor kind {kind!r}")


_SEAM_FACTOR = {"wood": 0.42, "tiles": 0.62}  # seam or grout brightness relative to the floor


def _rect_distance(x: np.ndarray, y: np.ndarray, hl: float, hw: float) -> np.ndarray:
    """Distance [m] outside an axis-aligned rectangle ±hl × ±hw (0 inside)."""
    dx = np.maximum(np.abs(x) - hl, 0.0)
    dy = np.maximum(np.abs(y) - hw, 0.0)
    return np.hypot(dx, dy)


def _hand_polygons(hand: Hand) -> list[np.ndarray]:
    """Palm and five fingers as convex polygons (K, 2) in the hand's frame, fingers +x."""

    def rounded(x0, x1, y0, y1, r, n=6):
        pts = []
        for cx, cy, a0 in (
            (x1 - r, y1 - r, 0.0),
            (x0 + r, y1 - r, 90.0),
            (x0 + r, y0 + r, 180.0),
            (x1 - r, y0 + r, 270.0),
        ):
            for a in np.radians(np.linspace(a0, a0 + 90.0, n)):
                pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
        return np.array(pts)

    polys = [rounded(-0.05, 0.045, -0.042, 0.042, 0.015)]  # palm 9.5 × 8.4 cm
    for y, length in ((0.030, 0.070), (0.010, 0.082), (-0.010, 0.078), (-0.029, 0.062)):
        polys.append(rounded(0.035, 0.040 + length, y - 0.0085, y + 0.0085, 0.008))
    thumb = rounded(0.0, 0.065, -0.011, 0.011, 0.009)
    c, s = math.cos(0.9), math.sin(0.9)
    polys.append(thumb @ np.array([[c, s], [-s, c]]) + (-0.01, 0.035))
    return polys


# ------------------------------------------------------------------ renderer
class FloorRenderer(SyntheticScene):
    """A :class:`SyntheticScene` over a real-looking floor (see the module docstring)."""

    def __init__(self, camera: CameraModel, spec: SceneSpec) -> None:
        self.spec = spec
        strips = []
        if spec.path is not None:
            strips.append(
                Strip(
                    spec.path,
                    TAPE_WIDTH_M,
                    spec.path_colour,
                    True,
                    spec.path_gaps_m,
                    spec.path_patches,
                )
            )
        self.strips = (*strips, *spec.others)
        super().__init__(
            camera,
            spec.path,
            marker=MarkerSpec(),
            tape=TapeSpec(width_m=TAPE_WIDTH_M, colour_bgr=spec.path_colour),
            degradation=spec.degradation,
            seed=spec.seed,
            body=spec.body,
        )

    # the static floor: pattern, strips, lamp and shadows
    def _render_floor(self, textured: bool) -> np.ndarray:
        cam, spec = self.camera, self.spec
        w, h = cam.image_size
        fx, fy = self._floor_coordinates()
        sky = ~np.isfinite(fx)
        fx = np.where(sky, 0.0, fx).astype(np.float32)
        fy = np.where(sky, 0.0, fy).astype(np.float32)
        pix = np.maximum(np.hypot(np.gradient(fx, axis=1), np.gradient(fy, axis=1)), 1e-4)
        factor, seam = _floor_albedo(spec.floor.kind, fx, fy, pix, self._rng)
        img = factor[..., None] * np.asarray(spec.floor.colour_bgr, np.float32)
        if seam is not None:
            img *= (1.0 - (1.0 - _SEAM_FACTOR[spec.floor.kind]) * seam)[..., None]
        tape_grain = 1.0 + 0.015 * _sample(_noise_tile(self._rng, 512, 0.8), fx / 0.003, fy / 0.003)
        for strip in self.strips:
            alpha = self._strip_alpha(strip, (h, w))
            colour = tape_grain[..., None] * np.asarray(strip.colour_bgr, np.float32)
            img = img * (1.0 - alpha[..., None]) + colour * alpha[..., None]
        img *= self._floor_light(fx, fy)[..., None]
        img[sky] = (90.0, 90.0, 90.0)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)

    def _strip_alpha(self, strip: Strip, shape: tuple[int, int]) -> np.ndarray:
        raster = self._board_raster
        alpha = strip_coverage(raster, strip.centreline_m, strip.width_m, shape)
        if not (strip.gaps_m or strip.patches):
            return alpha
        ref = ReferencePath.from_polyline(strip.centreline_m, smooth_m=0.0)
        for s0, s1 in strip.gaps_m:
            cut = _offset_piece(ref, s0, s1, 0.0)
            alpha *= 1.0 - strip_coverage(raster, cut, 2.0 * strip.width_m, shape)
        if strip.patches:
            ang = np.linspace(0.0, 2 * math.pi, 20, endpoint=False)
            outlines = []
            for s, off, r in strip.patches:
                p = ref.at(s)
                c = (p.x_m - off * math.sin(p.heading_rad), p.y_m + off * math.cos(p.heading_rad))
                disc = np.column_stack(
                    [c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), np.zeros(20)]
                )
                if (o := raster.outline_px(disc)) is not None:
                    outlines.append(o)
            alpha *= 1.0 - strip.wear_strength * _coverage(raster, outlines, shape)
        return alpha

    def _floor_light(self, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
        """Lamp beside the camera (as the plain renderer) times the shadows."""
        centre = self.camera.camera_centre_m
        r2 = (fx - centre[0] - 0.7) ** 2 + (fy - centre[1] - 0.4) ** 2
        light = 1.0 - 0.25 * np.minimum(r2 / (3.0 * centre[2]) ** 2, 1.0)
        lit = self.spec.lighting
        pose = self.spec.pose
        if lit.robot_shadow > 0.0 and pose is not None:
            # cast away from the lamp: shifted ~8 cm, blurred over ~3 cm, a bit larger than the body
            lamp = np.array([centre[0] + 0.7, centre[1] + 0.4])
            away = np.array([pose.x_m, pose.y_m]) - lamp
            away = away / np.linalg.norm(away) * 0.08
            c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
            dx, dy = fx - pose.x_m - away[0], fy - pose.y_m - away[1]
            xr, yr = c * dx + s * dy, -s * dx + c * dy
            b = self.spec.body
            d = _rect_distance(
                xr - b.centre_m[0], yr - b.centre_m[1], b.length_m / 2, b.width_m / 2
            )
            light *= 1.0 - lit.robot_shadow * np.exp(-0.5 * (d / 0.03) ** 2)
        if lit.band is not None:
            a, b2, half, depth = lit.band
            a, b2 = np.asarray(a), np.asarray(b2)
            t = (b2 - a) / np.linalg.norm(b2 - a)
            dist = np.abs(-(fx - a[0]) * t[1] + (fy - a[1]) * t[0])
            pix = np.maximum(np.hypot(np.gradient(fx, axis=1), np.gradient(fy, axis=1)), 1e-4)
            inside = np.clip((half - dist) / pix + 0.5, 0.0, 1.0)  # a hard edge, antialiased
            light *= 1.0 - depth * inside
        return light.astype(np.float32)

    def _brightness_map(self, shape: tuple[int, int]) -> np.ndarray | None:
        g, v = self.degradation, self.spec.lighting.vignette
        base = super()._brightness_map(shape)
        if v == 0.0:
            return base
        h, w = shape
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        vig = (1.0 - v * r2**1.5)[..., None]
        if base is None:
            return vig * g.gain
        return vig * base

    def _degrade(
        self, img: np.ndarray, t_s: float, roi: tuple[int, int, int, int] | None = None
    ) -> np.ndarray:
        glare = self.spec.lighting.glare
        if glare is not None:
            u, v, sigma, peak = glare
            h, w = img.shape[:2]
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            spot = peak * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma**2))
            img = np.clip(img + spot[..., None] + 0.5, 0, 255).astype(np.uint8)
            roi = None  # the glare changed the whole image: blur all of it, not only the robot
        return super()._degrade(img, t_s, roi)

    def _noise_for(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One frame per scene: draw just that frame's noise (the field trick costs 0.5 s),
        as the base class's positive and negative uint8 parts."""
        h, w = self.camera.height, self.camera.width
        rng = np.random.default_rng(self.seed + 7919)
        noise = rng.standard_normal((h, w, 3), dtype=np.float32) * self.degradation.noise_sigma
        noise = np.clip(np.round(noise), -255, 255)
        return np.maximum(noise, 0).astype(np.uint8), np.maximum(-noise, 0).astype(np.uint8)

    def robot_polygons(self, pose: Pose) -> list[tuple[np.ndarray, tuple]]:
        polys = super().robot_polygons(pose)
        hand = self.spec.hand
        if hand is not None:
            c, s = math.cos(hand.yaw_rad), math.sin(hand.yaw_rad)
            for i, p in enumerate(_hand_polygons(hand)):
                xy = p @ np.array([[c, s], [-s, c]]) + np.asarray(hand.centre_m)
                pts = np.column_stack([xy, np.full(len(xy), hand.height_m)])
                shade = 1.0 if i == 0 else 0.93
                polys.append(
                    (self._to_floor(pose, pts), tuple(int(shade * k) for k in hand.colour_bgr))
                )
        return polys

    @staticmethod
    def _to_floor(pose: Pose, pts: np.ndarray) -> np.ndarray:
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        out = pts.copy()
        out[:, 0] = pose.x_m + c * pts[:, 0] - s * pts[:, 1]
        out[:, 1] = pose.y_m + s * pts[:, 0] + c * pts[:, 1]
        return out

    def hidden_px(self, pose: Pose | None) -> np.ndarray:
        """Pixels (h, w) under the robot's (and hand's) silhouette: more than half covered."""
        w, h = self.camera.image_size
        if pose is None:
            return np.zeros((h, w), bool)
        outlines = [
            o
            for o in self.raster.outlines_px([p for p, _ in self.robot_polygons(pose)])
            if o is not None
        ]
        return _coverage(self.raster, outlines, (h, w)) > 0.5


# ------------------------------------------------------------------ the catalogue
def _specs() -> dict[str, SceneSpec]:
    paper, curvy = paper_path(), curvy_path()
    pp, cp = _pts(paper), _pts(curvy)
    paper_start = Pose(0.27, 0.39, math.radians(5.0))  # data/scenarios/paper.toml's robot_start
    mid_curvy = _pose_on(curvy, CURVY_MID_S)
    specs = [
        SceneSpec(
            "plain_paper",
            "control: the plain renderer's floor, paper path, robot at the start",
            "path",
            pp,
            paper_start,
        ),
        SceneSpec(
            "plain_curvy",
            "control: the plain renderer's floor, curvy path, robot mid-path",
            "path",
            cp,
            mid_curvy,
        ),
        SceneSpec(
            "wood",
            "wood planks with dark seams, paper path, robot at the start",
            "path",
            pp,
            paper_start,
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=1,
        ),
        SceneSpec(
            "tiles",
            "30 cm tiles with grey grout lines, curvy path, robot mid-path",
            "path",
            cp,
            mid_curvy,
            floor=Floor("tiles", (200.0, 205.0, 210.0)),
            seed=2,
        ),
        SceneSpec(
            "red_strip",
            "a short red tape strip 4 cm beside the paper path (a distractor)",
            "path",
            pp,
            paper_start,
            others=(Strip(_offset_piece(paper, 0.25, 0.37, -0.045), colour_bgr=RED_TAPE),),
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=3,
        ),
        SceneSpec(
            "cable",
            "a 5 mm black cable lying across the paper path's arc, plain floor",
            "path",
            pp,
            paper_start,
            others=(
                Strip(
                    np.column_stack(
                        [
                            np.linspace(0.35, 1.3, 120),
                            0.15
                            + 0.55 * np.linspace(0, 1, 120) ** 1.3
                            + 0.03 * np.sin(np.linspace(0, 9, 120)),
                        ]
                    ),
                    width_m=0.005,
                    colour_bgr=(28, 28, 30),
                    is_tape=False,
                ),
            ),
            seed=4,
        ),
        SceneSpec(
            "worn_tape",
            "worn tape: 6 gaps across it, 25 light patches inside it, concrete floor",
            "path",
            cp,
            mid_curvy,
            path_gaps_m=(
                (0.10, 0.112),
                (0.33, 0.345),
                (0.80, 0.808),
                (0.98, 0.995),
                (1.20, 1.215),
                (1.36, 1.37),
            ),
            path_patches=tuple(
                (float(s), float(o), float(r))
                for s, o, r in zip(
                    np.linspace(0.05, 1.45, 25),
                    np.random.default_rng(5).uniform(-0.004, 0.004, 25),
                    np.random.default_rng(6).uniform(0.004, 0.008, 25),
                    strict=True,
                )
            ),
            floor=Floor("concrete", (150.0, 152.0, 155.0)),
            seed=5,
        ),
        SceneSpec(
            "hand_over_marker",
            "a hand 4 cm above the marker hides it; the dark body stands mid-path",
            "path",
            cp,
            mid_curvy,
            body=BodySpec(top_bgr=(48, 44, 42), side_bgr=(32, 30, 28)),
            hand=Hand(height_m=0.19, centre_m=(0.0, 0.0), yaw_rad=2.3),
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=6,
        ),
        SceneSpec(
            "stub",
            "a perpendicular black stub, 8 cm, 3 cm off the paper path's edge; concrete",
            "path",
            pp,
            paper_start,
            others=(Strip(_stub(paper, 0.30, 0.03, 0.08, side=-1.0)),),
            floor=Floor("concrete", (150.0, 152.0, 155.0)),
            seed=7,
        ),
        SceneSpec(
            "carpet",
            "grey-blue carpet (fibre noise ±13 %), curvy path",
            "path",
            cp,
            mid_curvy,
            floor=Floor("carpet", (120.0, 112.0, 104.0)),
            seed=8,
        ),
        SceneSpec(
            "soft_shadow",
            "the robot's soft shadow (45 % deep, ~3 cm penumbra) over the tape; curvy path",
            "path",
            cp,
            mid_curvy,
            lighting=Lighting(robot_shadow=0.45),
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=9,
        ),
        SceneSpec(
            "shadow_band",
            "a hard shadow band 16 cm wide, 55 % deep, across the paper path twice",
            "path",
            pp,
            paper_start,
            lighting=Lighting(band=((0.52, 0.0), (0.95, 1.3), 0.08, 0.55)),
            seed=10,
        ),
        SceneSpec(
            "glare",
            "a glare spot (+140 grey levels, σ 45 px) on the paper path's straight",
            "path",
            pp,
            paper_start,
            lighting=Lighting(
                glare=(_pixel_of(0.62, 0.40)[0], _pixel_of(0.62, 0.40)[1], 45.0, 140.0)
            ),
            floor=Floor("tiles", (200.0, 205.0, 210.0)),
            seed=11,
        ),
        SceneSpec(
            "low_light",
            "low light: 30 % gain, noise σ 6 grey levels; curvy path",
            "path",
            cp,
            mid_curvy,
            degradation=Degradation(noise_sigma=6.0, blur_px=0.6, gain=0.3),
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=12,
        ),
        SceneSpec(
            "vignette",
            "vignetting: corners 50 % darker, plus a left-right gradient; paper path",
            "path",
            pp,
            paper_start,
            lighting=Lighting(vignette=0.5),
            degradation=Degradation(noise_sigma=2.0, blur_px=0.6, gradient=0.3),
            floor=Floor("concrete", (150.0, 152.0, 155.0)),
            seed=13,
        ),
        SceneSpec(
            "blue_tape",
            "blue tape on a dark grey floor of the same brightness (grey ≈ 85); curvy path",
            "path",
            cp,
            mid_curvy,
            path_colour=(165, 95, 35),
            floor=Floor("concrete", (84.0, 86.0, 88.0)),
            seed=14,
        ),
        SceneSpec(
            "green_tape",
            "green tape on a grey floor of the same brightness (grey ≈ 111); paper path",
            "path",
            pp,
            paper_start,
            path_colour=(70, 150, 50),
            floor=Floor("plain", (108.0, 111.0, 114.0)),
            seed=15,
        ),
        SceneSpec(
            "yellow_tape",
            "yellow tape on light tiles of the same brightness (grey ≈ 192); paper path",
            "path",
            pp,
            paper_start,
            path_colour=(40, 205, 230),
            floor=Floor("tiles", (188.0, 192.0, 196.0)),
            seed=16,
        ),
        SceneSpec(
            "white_tape",
            "white tape on a light grey floor (tape 238, floor ≈ 208: lighter, 13 %); curvy",
            "path",
            cp,
            mid_curvy,
            path_colour=(238, 238, 236),
            floor=Floor("plain", (205.0, 208.0, 212.0)),
            seed=17,
        ),
        SceneSpec(
            "y_branch",
            "a Y: a 35 cm stem, then two equal arms ±50°; which arm is the path is unknowable",
            "ambiguous",
            _pts(_y_arm(+1.0)),
            paper_start,
            others=(Strip(_pts(_y_arm(-1.0))[_y_stem_samples() :]),),
            seed=18,
        ),
        SceneSpec(
            "crossing_tape",
            "a second equal tape crosses the paper path's straight at 90°",
            "path",
            pp,
            paper_start,
            others=(Strip(_segment((0.58, 0.10), (0.58, 0.78))),),
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=19,
        ),
        SceneSpec(
            "self_crossing",
            "a path that loops round 270° and crosses its own start at 90°",
            "path",
            _pts(_loop_path()),
            _pose_on(_loop_path(), 0.12),
            floor=Floor("tiles", (200.0, 205.0, 210.0)),
            seed=20,
        ),
        SceneSpec(
            "no_tape",
            "the robot on a wood floor, no tape anywhere",
            "no_path",
            None,
            paper_start,
            floor=Floor("wood", (95.0, 140.0, 185.0)),
            seed=21,
        ),
        SceneSpec(
            "only_distractors",
            "only distractors: a 12 cm red strip and an 8 cm black stub, away from the robot",
            "no_path",
            None,
            paper_start,
            others=(
                Strip(_segment((0.80, 0.55), (0.92, 0.55)), colour_bgr=RED_TAPE),
                Strip(_segment((0.55, 0.85), (0.55, 0.93))),
            ),
            floor=Floor("tiles", (200.0, 205.0, 210.0)),
            seed=22,
        ),
    ]
    return {s.name: s for s in specs}


SPECS = _specs()
SCENE_NAMES = tuple(SPECS)


@cache
def floor_scene(name: str) -> FloorScene:
    """The scene ``name`` of :data:`SCENE_NAMES`, rendered (cached)."""
    spec = SPECS[name]
    t0 = time.perf_counter()
    camera = default_camera()
    r = FloorRenderer(camera, spec)
    image, truth = r.render(spec.pose)
    hidden = r.hidden_px(spec.pose)
    render_s = time.perf_counter() - t0
    if spec.start_xy_m is not None:
        start = spec.start_xy_m
    elif spec.pose is not None:
        start = (round(spec.pose.x_m, 2), round(spec.pose.y_m, 2))
    elif spec.path is not None:
        start = (round(float(spec.path[0, 0]), 2), round(float(spec.path[0, 1]), 2))
    else:
        start = (0.65, 0.65)
    image.setflags(write=False)
    hidden.setflags(write=False)
    return FloorScene(
        name=spec.name,
        what=spec.what,
        expectation=spec.expectation,
        image=image,
        camera=camera,
        pose=spec.pose,
        start_xy_m=start,
        path_m=spec.path,
        other_tapes_m=tuple(s.centreline_m for s in spec.others if s.is_tape),
        tape_width_m=TAPE_WIDTH_M,
        marker_detectable=truth.marker_visible and spec.hand is None,
        hidden_px=hidden,
        truth=truth,
        render_s=render_s,
    )
