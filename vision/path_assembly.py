"""Stage 4 of path detection: measured pieces joined into the one path.

One path is chosen, not one path or nothing: it grows from the piece where the robot stands
into continuations of the tape's width and direction (a gap is where the robot's body, a
worn stretch or a crossing hides the tape), each gap bridged by a cubic Hermite curve
matching both tangents. What it does not reach — a distractor strip, a cable, the other
strand of a crossing — is reported, not joined.

In: measured centreline pieces (floor metres). Out: :class:`Assembly`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wmrtrack.vision.centreline import Piece
from wmrtrack.vision.path_types import PathDetectionError, PathSettings


def hermite(a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray, step: float):
    """Cubic Hermite points strictly between a and b with unit tangents ta, tb."""
    gap = float(np.linalg.norm(b - a))
    n = max(2, math.ceil(gap / step))
    u = np.linspace(0.0, 1.0, n + 1)[1:-1, None]
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * a + h10 * gap * ta + h01 * b + h11 * gap * tb


def end_tangent(points: np.ndarray, at_start: bool, span_m: float = 0.06) -> np.ndarray:
    """Unit direction pointing *out of* the polyline at one end.

    The derivative at the end of a quadratic fitted (in arc length) to the last ``span_m``:
    a chord over the last 2 cm swings by degrees with the centreline's noise, which a long
    bridge (0.4 m under the robot) turns into centimetres; the fit is exact on an arc.
    """
    p = points[::-1] if at_start else points
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(s, s[-1] - span_m))
    k = min(max(k, 0), len(p) - 2)
    q, t = p[k:], s[k:] - s[-1]
    if len(q) >= 4:
        # x(t) and y(t) quadratic in one least-squares solve; the slope at t = 0 is the
        # linear coefficient
        design = np.column_stack([t * t, t, np.ones_like(t)])
        d = np.linalg.lstsq(design, q, rcond=None)[0][1]
    else:
        d = p[-1] - p[k]
    return d / max(float(np.linalg.norm(d)), 1e-12)


@dataclass(frozen=True)
class Assembly:
    """The chosen path (ordered as grown, not yet from the start), the (start, end) points
    of its bridged gaps, and the pieces left out of it."""

    points: np.ndarray
    gaps: tuple[tuple[np.ndarray, np.ndarray], ...]
    others: tuple[Piece, ...]


# a piece is the same tape if its measured width is within this factor of the tape's
WIDTH_RATIO_MAX = 1.8
# two continuations whose costs are within this factor of each other are a real branch
AMBIGUOUS_COST_RATIO = 1.5
# a bridge may cross this many tape widths of bare floor in view (worn tape: a few mm)
MAX_OPEN_FLOOR_WIDTHS = 4.0
# metres of bare, visible floor along a polyline (the longest run); see _continuations
OpenFloor = Callable[[np.ndarray], float]
# a bridged gap may not imply an arc tighter than this many tape widths
MIN_RADIUS_WIDTHS = 2.5
_TURN_WEIGHT = 2.0  # cost of a continuation per (1 − cos) of each turn, in gap lengths


def same_tape(width_m: float, tape_width_m: float) -> bool:
    """Whether a piece measured ``width_m`` wide can be the tape (a cable, a seam or a
    wider strip cannot)."""
    r = width_m / tape_width_m
    return math.isfinite(r) and 1.0 / WIDTH_RATIO_MAX <= r <= WIDTH_RATIO_MAX


@dataclass(frozen=True)
class _Candidate:
    cost: float
    piece: int
    at_start: bool  # the piece is entered at its first point (else its last)
    where: np.ndarray  # the gap's start


def _continuations(
    end: np.ndarray,
    out_dir: np.ndarray,
    pieces: list[Piece],
    free: set[int],
    settings: PathSettings,
    min_radius_m: float,
    open_floor: OpenFloor | None,
    max_open_m: float,
    tangents: dict[tuple[int, bool], np.ndarray],
) -> list[_Candidate]:
    """Unused pieces the path can continue into from ``end`` heading ``out_dir``, cheapest
    first.

    A continuation turns by at most ``max_turn_into_gap_deg`` into the gap and out of it,
    and the arc it implies (the chord and the total turn) is no tighter than
    ``min_radius_m``: at a crossing the strand at right angles is 45° either side of the
    gap, and only the radius, a few centimetres, says it is not the tape's way on. A gap
    may cross at most ``max_open_m`` of floor the camera sees bare (``open_floor``): the
    tape is hidden by the robot, worn through for a few millimetres, or crossed by another
    strand, never missing for a hand's breadth in plain view.
    """
    cos_max = math.cos(math.radians(settings.max_turn_into_gap_deg))
    found = []
    for j in free:
        pts = pieces[j].points
        for at_start in (True, False):
            b = pts[0] if at_start else pts[-1]
            into = -tangents[j, at_start]  # direction of travel into the piece
            d = b - end
            dist = float(np.linalg.norm(d))
            if dist > settings.max_gap_m:
                continue
            turn = float(np.clip(out_dir @ into, -1.0, 1.0))
            cost_turn = 1.0 - turn
            if dist > 2 * settings.step_m:
                u = d / dist
                c1, c2 = float(out_dir @ u), float(into @ u)
                if c1 < cos_max or c2 < cos_max:
                    continue
                half_turn = 0.5 * math.acos(turn)
                if half_turn > 1e-9 and dist / (2.0 * math.sin(half_turn)) < min_radius_m:
                    continue
                cost_turn += (1.0 - c1) + (1.0 - c2)
            elif turn < cos_max:
                continue
            if open_floor is not None and dist > max_open_m:
                bridge = hermite(end, out_dir, b, into, settings.step_m)
                if open_floor(np.vstack([end, bridge, b])) > max_open_m:
                    continue
            cost = max(dist, settings.step_m) * (1.0 + _TURN_WEIGHT * cost_turn)
            found.append(_Candidate(cost, j, at_start, end))
    return sorted(found, key=lambda c: c.cost)


def _seed(pieces: list[Piece], start_xy: np.ndarray | None, max_m: float) -> int | None:
    """The piece the path grows from: the one nearest the start point (where the robot
    stands; None if none is within ``max_m`` of it), else the longest."""
    if start_xy is None:
        return int(np.argmax([_length(p.points) for p in pieces]))
    dist = [float(np.min(np.linalg.norm(p.points - start_xy, axis=1))) for p in pieces]
    best = int(np.argmin(dist))
    return best if dist[best] <= max_m else None


def _length(points: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def choose_path(
    pieces: list[Piece],
    settings: PathSettings,
    tape_width_m: float,
    start_xy: np.ndarray | None = None,
    open_floor: OpenFloor | None = None,
) -> Assembly:
    """The one path among the measured pieces.

    It grows from the piece nearest ``start_xy`` (else the longest) at both ends, each time
    into the cheapest continuation of the tape's width — short gaps that keep the direction
    — and bridges the gap with a cubic Hermite curve. Pieces of another width (a cable, a
    seam) are never continued into; pieces nothing leads to are left out and returned as
    ``others``. Where two continuations cost about the same, the tape really branches (a Y
    of two tapes): that is an error naming the place. ``open_floor`` tells how much bare,
    visible floor a bridge would cross (see :func:`_continuations`).

    The path must start within ``settings.max_start_distance_m`` of ``start_xy`` and be at
    least ``settings.min_path_m`` long: a strip of tape elsewhere, or a short piece, is
    not a path to follow.

    Raises
    ------
    PathDetectionError
        No piece of the tape's width, none near the start, a path too short, or an
        ambiguous branch.
    """
    usable = [i for i, p in enumerate(pieces) if same_tape(p.width_m, tape_width_m)]
    if not usable:
        widths = ", ".join(f"{p.width_m * 1e3:.0f}" for p in pieces)
        raise PathDetectionError(
            f"no piece of tape {tape_width_m * 1e3:.0f} mm wide "
            f"(pieces {widths} mm wide): check [tape] width_m"
        )
    seed = _seed([pieces[i] for i in usable], start_xy, settings.max_start_distance_m)
    if seed is None:
        raise PathDetectionError(
            f"no tape within {settings.max_start_distance_m} m of the robot at "
            f"({start_xy[0]:.3f}, {start_xy[1]:.3f}) m: {len(usable)} piece(s) of tape "
            f"elsewhere ({_where(pieces[i] for i in usable)})"
        )
    seed = usable[seed]
    free = set(usable) - {seed}
    min_radius = MIN_RADIUS_WIDTHS * tape_width_m
    max_open = MAX_OPEN_FLOOR_WIDTHS * tape_width_m
    # each free piece's end directions, once: a growing path asks for them at every step
    tangents = {(j, a): end_tangent(pieces[j].points, a) for j in free for a in (True, False)}
    path = pieces[seed].points.copy()
    gaps: list[tuple[np.ndarray, np.ndarray]] = []
    for grow_start in (False, True):  # grow the end, then the start
        while free:
            p = path[::-1] if grow_start else path  # the growing end last
            end, out_dir = p[-1], end_tangent(p, at_start=False)
            cands = _continuations(
                end, out_dir, pieces, free, settings, min_radius, open_floor, max_open, tangents
            )
            if not cands:
                break
            best = cands[0]
            rival = next((c for c in cands[1:] if c.piece != best.piece), None)
            if rival is not None and rival.cost < AMBIGUOUS_COST_RATIO * best.cost:
                raise AmbiguousPathError(end, [pieces[best.piece], pieces[rival.piece]])
            nxt = pieces[best.piece].points
            nxt = nxt if best.at_start else nxt[::-1]
            bridge = hermite(
                end, out_dir, nxt[0], -end_tangent(nxt, at_start=True), settings.step_m
            )
            p = np.vstack([p, bridge, nxt])
            gaps.append((end, nxt[0]))
            free.discard(best.piece)
            path = p[::-1] if grow_start else p
    used = set(usable) - free
    others = tuple(p for i, p in enumerate(pieces) if i not in used)
    if _length(path) < settings.min_path_m:
        raise PathDetectionError(
            f"the longest path is {_length(path):.3f} m, shorter than the "
            f"{settings.min_path_m} m a path must be: {len(pieces)} piece(s) of tape seen "
            f"({_where(pieces)})"
        )
    return Assembly(path, tuple(gaps), others)


def _where(pieces) -> str:
    """'0.12 m at (0.80, 0.55), …': each piece's length and middle."""
    out = []
    for p in pieces:
        mid = p.points[len(p.points) // 2]
        out.append(f"{_length(p.points):.2f} m at ({mid[0]:.2f}, {mid[1]:.2f})")
    return ", ".join(out[:6]) + (", …" if len(out) > 6 else "")


class AmbiguousPathError(PathDetectionError):
    """The tape branches: two continuations of the same width from one place."""

    def __init__(
        self,
        where_m: np.ndarray,
        branches: list[Piece],
        where_px: tuple[float, float] | None = None,
    ) -> None:
        self.where_m = np.asarray(where_m, dtype=np.float64)
        self.branches = branches
        at = f"({self.where_m[0]:.3f}, {self.where_m[1]:.3f}) m on the floor"
        if where_px is not None:
            at += f", pixel ({where_px[0]:.0f}, {where_px[1]:.0f})"
        super().__init__(
            f"the tape branches near {at}: two continuations of the tape's width, neither "
            "clearly straight on; an open path without branches is needed"
        )


def gap_intervals(
    path: np.ndarray, gap_ends: list[tuple[np.ndarray, np.ndarray]]
) -> tuple[tuple[float, float], ...]:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    out = []
    for a, b in gap_ends:
        sa = float(s[int(np.argmin(np.linalg.norm(path - a, axis=1)))])
        sb = float(s[int(np.argmin(np.linalg.norm(path - b, axis=1)))])
        out.append((min(sa, sb), max(sa, sb)))
    return tuple(sorted(out))
