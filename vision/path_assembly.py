"""Stage 4 of path detection: measured pieces joined into the one path.

Chains are joined end to end, shortest plausible gap first (a gap is where the robot's body
or a missing piece hides the tape), each gap bridged by a cubic Hermite curve matching both
tangents.

In: centreline pieces (floor metres). Out: one ordered polyline and its bridged gaps.
"""

from __future__ import annotations

import math

import numpy as np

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


def end_tangent(points: np.ndarray, at_start: bool, span_m: float = 0.02) -> np.ndarray:
    """Unit direction pointing *out of* the polyline at one end."""
    p = points if not at_start else points[::-1]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(s, s[-1] - span_m))
    k = min(max(k, 0), len(p) - 2)
    d = p[-1] - p[k]
    return d / max(float(np.linalg.norm(d)), 1e-12)


def assemble(
    pieces: list[np.ndarray], settings: PathSettings
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Join pieces into one ordered polyline, shortest plausible gap first."""
    cos_max = math.cos(math.radians(settings.max_turn_into_gap_deg))
    paths = [p.copy() for p in pieces]
    gaps: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in paths]
    while len(paths) > 1:
        best = None
        for i in range(len(paths)):
            for j in range(len(paths)):
                if i == j:
                    continue
                for ei in (True, False):  # join path i's end (ei: its start) ...
                    for sj in (True, False):  # ... to path j's start (sj) or end
                        a = paths[i][0] if ei else paths[i][-1]
                        b = paths[j][0] if sj else paths[j][-1]
                        d = b - a
                        dist = float(np.linalg.norm(d))
                        if dist > settings.max_gap_m:
                            continue
                        ta = end_tangent(paths[i], ei)
                        tb = -end_tangent(paths[j], sj)  # direction of travel into j
                        if dist > 2 * settings.step_m:
                            u = d / dist
                            if float(ta @ u) < cos_max or float(tb @ u) < cos_max:
                                continue
                        elif float(ta @ tb) < cos_max:
                            continue
                        if best is None or dist < best[0]:
                            best = (dist, i, j, ei, sj)
        if best is None:
            raise PathDetectionError(
                f"the tape is in {len(paths)} pieces that do not join into one path "
                f"(gaps longer than {settings.max_gap_m} m or at a sharp angle)"
            )
        _, i, j, ei, sj = best
        first = paths[i][::-1] if ei else paths[i]  # ends where the gap starts
        second = paths[j] if sj else paths[j][::-1]  # starts where the gap ends
        ta = end_tangent(first, at_start=False)
        tb = -end_tangent(second, at_start=True)
        bridge = hermite(first[-1], ta, second[0], tb, settings.step_m)
        merged = np.vstack([first, bridge, second])
        gap_marks = [(first[-1], second[0]), *gaps[i], *gaps[j]]
        for k in sorted((i, j), reverse=True):
            del paths[k]
            del gaps[k]
        paths.append(merged)
        gaps.append(gap_marks)
    # each gap is a (start, end) pair of arc lengths; tuple() of it cannot tell a type
    # checker that it has two elements, hence the ignore
    return paths[0], [tuple(g) for g in gaps[0]]  # type: ignore[misc]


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
