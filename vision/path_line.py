"""The taped path's centreline, in floor metres, from one camera image.

Four stages, one module each, each passing values to the next:

1. *Mask* (:mod:`~wmrtrack.vision.tape_mask`): how much each pixel looks like tape,
   relative to the floor's local brightness; the robot's silhouette is masked out.
2. *Topology* (:mod:`~wmrtrack.vision.path_topology`): the mask's skeleton cut into simple
   chains at its junctions.
3. *Measure* (:mod:`~wmrtrack.vision.centreline`): each chain's centre measured on the
   floor, by profiles across the tape laid out in metres; the ends where the tape ends.
4. *Assemble* (:mod:`~wmrtrack.vision.path_assembly`): the pieces joined into one path,
   the gaps bridged; the path starts at the end nearest the robot and is resampled every
   ``step_m`` (5 mm by default).

The result becomes ``control.path.ReferencePath.from_polyline(points_m)`` in the app.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.vision.centreline import (
    Piece,
    Sampler,
    extend_into_hidden,
    fit_end,
    measure_chain,
    resample,
    smooth,
    tape_level,
)
from wmrtrack.vision.path_assembly import (
    AmbiguousPathError,
    choose_path,
    end_tangent,
    gap_intervals,
)
from wmrtrack.vision.path_topology import Chains, skeleton_chains
from wmrtrack.vision.path_types import PathDetectionError, PathLine, PathSettings
from wmrtrack.vision.tape_mask import (
    MIN_TAPE_STEP_GREY,
    TapeSpec,
    appearance_candidates,
    describe,
    make_planes,
    tape_mask,
    tape_strength,
    usable_mask,
)

__all__ = [
    "MIN_TAPE_STEP_GREY",
    "AmbiguousPathError",
    "PathDetectionError",
    "PathLine",
    "PathSettings",
    "TapeSpec",
    "detect_path",
    "robot_exclusion_px",
    "tape_strength",
    "tape_width_px_max",
]


def robot_exclusion_px(
    camera: CameraModel,
    centre_xy_m: tuple[float, float],
    radius_m: float,
    height_m: float,
    n: int = 32,
) -> np.ndarray:
    """Image polygon (M, 2) [px] covering a vertical cylinder (the robot's body).

    The convex hull of the projected bottom and top circles: the body and everything on
    it (marker, wheels) is hidden from the tape search.
    """
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.column_stack(
        [centre_xy_m[0] + radius_m * np.cos(a), centre_xy_m[1] + radius_m * np.sin(a)]
    )
    pts = np.vstack(
        [np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.full(n, height_m)])]
    )
    px = camera.project(pts)
    px = px[np.all(np.isfinite(px), axis=1)]
    return cv2.convexHull(px.astype(np.float32)).reshape(-1, 2).astype(np.float64)


def tape_width_px_max(camera: CameraModel, width_m: float) -> float:
    """The widest the tape can look anywhere in the image [px] (nearest floor point)."""
    w, h = camera.image_size
    grid = np.array([[u, v] for u in np.linspace(0, w - 1, 5) for v in np.linspace(0, h - 1, 5)])
    floor = camera.intersect_plane(grid, 0.0)
    dist = np.linalg.norm(floor - camera.camera_centre_m, axis=1)
    return float(camera.fx * width_m / np.nanmin(dist))


def detect_path(
    image: np.ndarray,
    camera: CameraModel,
    tape: TapeSpec = TapeSpec(),
    settings: PathSettings = PathSettings(),
    start_near_xy_m: tuple[float, float] | None = None,
    exclude_px: list[np.ndarray] | None = None,
) -> PathLine:
    """The tape centreline as an ordered N×2 floor polyline [m].

    Parameters
    ----------
    image
        BGR or grey frame of the camera's size.
    camera
        Calibrated camera (floor frame z = 0 is the tape's plane).
    tape, settings
        What the tape looks like; how the line is extracted.
    start_near_xy_m
        The robot's position: the path starts at the end nearest it (nearest the floor
        origin when not given).
    exclude_px
        Image polygons where the tape is not to be looked for (the robot's silhouette):
        tape hidden there is bridged as a gap.

    Raises
    ------
    PathDetectionError
        No tape, a branching or self-crossing tape, a closed loop, or pieces that cannot
        be joined into one path.
    """
    h, w = image.shape[:2]
    if (w, h) != tuple(camera.image_size):
        raise ValueError(
            f"image is {w}x{h} but the camera model is "
            f"{camera.image_size[0]}x{camera.image_size[1]}"
        )
    tape_px = tape_width_px_max(camera, tape.width_m)
    usable = usable_mask((h, w), exclude_px)
    errors: list[PathDetectionError] = []
    for spec in appearance_candidates(image, tape, tape_px, usable):
        try:
            return _detect(image, camera, spec, settings, start_near_xy_m, usable, tape_px)
        except AmbiguousPathError:
            raise  # the tape as it looks branches: a finding, not a miss
        except PathDetectionError as exc:
            errors.append(exc)
    if not errors:
        raise PathDetectionError(
            "no tape found in the image: nothing stands out from the floor around it, "
            "darker, lighter or in colour"
        )
    raise errors[0]


def _detect(
    image: np.ndarray,
    camera: CameraModel,
    tape: TapeSpec,
    settings: PathSettings,
    start_near_xy_m: tuple[float, float] | None,
    usable: np.ndarray,
    tape_px: float,
) -> PathLine:
    """detect_path with one appearance of the tape; ``usable`` 0 where the robot hides."""
    excluded = bool(np.any(usable == 0))
    planes = make_planes(image, tape, tape_px)
    # the mask only feeds the topology, so it is made at the topology's resolution
    scale = settings.topology_scale
    mask = tape_mask(planes, usable, tape, scale, tape_px)
    if cv2.countNonZero(mask) == 0:
        raise PathDetectionError(
            f"no tape found in the image (nothing {tape.contrast:.0%} "
            f"{_looks(tape)} than the floor around it)"
        )
    share = cv2.countNonZero(mask) / max(1, cv2.countNonZero(usable)) / (scale * scale)
    if share > MAX_TAPE_SHARE:
        raise PathDetectionError(
            f"{share:.0%} of the floor looks like tape ({describe(tape)}): no one tape "
            "stands out; set [tape] polarity, color_bgr and contrast by hand"
        )
    spur_px = max(6.0, 3.0 * tape_px * scale)
    chains = skeleton_chains(mask, scale, spur_px)
    sampler = Sampler(camera, planes, usable if excluded else None)
    pieces: list[Piece] = []
    if chains.open:
        # one pixel-to-floor solve for all chains: its Newton iteration costs per call, and
        # each point's result does not depend on the others in the batch
        floor_all = camera.intersect_plane(np.vstack([c.pixels for c in chains.open]), 0.0)
        splits = np.cumsum([len(c.pixels) for c in chains.open])[:-1]
        for chain, floor in zip(chains.open, np.split(floor_all[:, :2], splits), strict=True):
            pieces.extend(measure_chain(sampler, floor, tape, settings, chain.at_junction))
    pieces = [p for p in pieces if _length(p.points) >= settings.min_fragment_m]
    _refuse_a_loop(chains, camera)
    if not pieces:
        raise PathDetectionError(
            f"no piece of tape long enough to be a path (at least {settings.min_fragment_m} m)"
        )
    level = tape_level(sampler, [p.points for p in pieces])
    pieces = [
        Piece(smooth(p.points, settings.smooth_m / settings.step_m), p.width_m) for p in pieces
    ]
    if excluded:
        pieces = _into_hidden(pieces, camera, planes, usable, tape.width_m, level, settings)
    start = None if start_near_xy_m is None else np.asarray(start_near_xy_m, dtype=np.float64)
    try:
        chosen = choose_path(
            pieces, settings, tape.width_m, start, _open_floor(sampler, level, settings.step_m)
        )
    except AmbiguousPathError as exc:
        px = camera.project(np.array([[exc.where_m[0], exc.where_m[1], 0.0]]))[0]
        err = AmbiguousPathError(exc.where_m, exc.branches, (float(px[0]), float(px[1])))
        err.pieces_m = tuple(p.points for p in pieces)  # what was seen, for an overlay
        raise err from None
    except PathDetectionError as exc:
        exc.pieces_m = tuple(p.points for p in pieces)
        raise
    path = chosen.points
    for at_start in (True, False):
        path = fit_end(path, at_start, sampler, tape.width_m, level)
    ref = start if start is not None else np.zeros(2)
    if np.linalg.norm(path[-1] - ref) < np.linalg.norm(path[0] - ref):
        path = path[::-1]
    out = resample(path, settings.step_m)
    length = float(np.sum(np.linalg.norm(np.diff(out, axis=0), axis=1)))
    out.setflags(write=False)
    left_out = {id(p) for p in chosen.others}
    widths = [p.width_m for p in pieces if id(p) not in left_out]
    others = tuple(p.points for p in chosen.others)
    return PathLine(
        out,
        length,
        gap_intervals(out, list(chosen.gaps)),
        float(np.median(widths)) if widths else tape.width_m,
        others,
        tape,
    )


MAX_TAPE_SHARE = 0.12  # a tape covers a few % of a view; more is the floor's own texture
_HIDDEN_REACH_M = 0.25  # [m] the farthest a piece is followed into the robot's exclusion


def _into_hidden(
    pieces: list[Piece],
    camera: CameraModel,
    planes,
    usable: np.ndarray,
    width_m: float,
    level: float,
    settings: PathSettings,
) -> list[Piece]:
    """Each piece's ends that run into the excluded region followed into it, as far as the
    tape is seen clean (:func:`~wmrtrack.vision.centreline.extend_into_hidden`)."""
    free = Sampler(camera, planes, None)
    h, w = usable.shape
    out = []
    for piece in pieces:
        pts = piece.points
        for at_start in (True, False):
            if len(pts) < 4:
                break
            end = pts[0] if at_start else pts[-1]
            # the skeleton stops short of the mask's edge by up to a width or two
            reach = np.arange(1, 5)[:, None] * width_m
            ahead = end + reach * end_tangent(pts, at_start)
            px = camera.project(np.column_stack([ahead, np.zeros(len(ahead))]))
            ok = np.all(np.isfinite(px), axis=1)
            u = np.clip(np.round(px[ok, 0]).astype(int), 0, w - 1)
            v = np.clip(np.round(px[ok, 1]).astype(int), 0, h - 1)
            if np.any(usable[v, u] == 0):
                pts = extend_into_hidden(
                    pts, at_start, free, width_m, level, settings.step_m, _HIDDEN_REACH_M
                )
        out.append(Piece(pts, piece.width_m))
    return out


def _open_floor(sampler: Sampler, level: float, step_m: float):
    """Metres of bare floor in view along a polyline: its longest run of samples that are
    usable (not hidden by the robot, in the image) and below a quarter of the tape's level
    (tape washed out by glare keeps ~0.4 of it, bare wood or concrete 0–0.2)."""

    def run_m(points: np.ndarray) -> float:
        vals = sampler(resample(points, step_m))
        bare = np.isfinite(vals) & (vals < 0.25 * level)
        best = cur = 0
        for b in bare:
            cur = cur + 1 if b else 0
            best = max(best, cur)
        return best * step_m

    return run_m


def _looks(tape: TapeSpec) -> str:
    if tape.color_bgr is not None:
        return f"closer to the tape colour {tape.color_bgr} (BGR)"
    return "darker" if tape.polarity == "dark" else "lighter"


def _length(points: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def _refuse_a_loop(chains: Chains, camera: CameraModel) -> None:
    """A closed loop as long as the longest open chain is the tape itself: the reference
    path is open. A small loop is a ring of dirt or a worn patch, left out."""
    if not chains.loops:
        return

    def px_length(p: np.ndarray) -> float:
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

    longest_open = max((px_length(c.pixels) for c in chains.open), default=0.0)
    if max(px_length(p) for p in chains.loops) >= longest_open:
        raise PathDetectionError("the tape forms a closed loop; the path must be open")
