"""Scoring a detected path against a real-floor scene's truth (drivers/sim/floor_scenes.py).

:func:`score` gives the issue-12 figures:

- ``mean_m``: mean distance of the detected points to the true path centreline, over the
  detected points the camera sees (not under the robot body's or a hand's silhouette, where
  the tape is hidden and the detector can only bridge); ``mean_all_m`` over every point;
- ``within_3mm``: the fraction of the visible true centreline (5 mm samples that project
  inside the image and not under the silhouette) within 3 mm of the detected polyline;
- ``max_false_m``: the largest distance of any detected point from every true tape (path,
  distractors, the other arm of a Y): a point farther than one tape width is a false path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmrtrack.drivers.sim.floor_scenes import FloorScene

SAMPLE_M = 0.005
NEAR_M = 0.003


@dataclass(frozen=True)
class PathScore:
    mean_m: float
    mean_all_m: float
    within_3mm: float
    max_false_m: float
    n_visible: int


def distance_to_polyline(points_m: np.ndarray, line_m: np.ndarray) -> np.ndarray:
    """Distance (N,) of each point (N, 2) to the polyline (M, 2) [m]."""
    p = np.asarray(points_m, np.float64).reshape(-1, 2)
    line = np.asarray(line_m, np.float64).reshape(-1, 2)
    if len(line) == 1:
        return np.linalg.norm(p - line[0], axis=1)
    a, b = line[:-1], line[1:]
    ab = b - a
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = np.full(len(p), np.inf)
    for i in range(0, len(p), 256):  # chunks keep the (points × segments) arrays small
        q = p[i : i + 256, None, :]
        t = np.clip(np.einsum("nmj,mj->nm", q - a, ab) / len2, 0.0, 1.0)
        d = np.linalg.norm(q - (a + t[..., None] * ab), axis=2)
        out[i : i + 256] = d.min(axis=1)
    return out


def resample(line_m: np.ndarray, step_m: float = SAMPLE_M) -> np.ndarray:
    """Points every ``step_m`` along a polyline, both ends included."""
    line = np.asarray(line_m, np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], max(2, round(s[-1] / step_m) + 1))
    return np.column_stack([np.interp(t, s, line[:, 0]), np.interp(t, s, line[:, 1])])


def visible(points_m: np.ndarray, scene: FloorScene) -> np.ndarray:
    """(N,) bool: the floor point projects inside the image and not under the silhouette."""
    pts = np.column_stack([points_m, np.zeros(len(points_m))])
    px = scene.camera.project(pts)
    w, h = scene.camera.image_size
    ok = np.isfinite(px).all(axis=1)
    ui = np.round(np.where(ok, px[:, 0], -1)).astype(int)
    vi = np.round(np.where(ok, px[:, 1], -1)).astype(int)
    ok &= (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    ok[ok] = ~scene.hidden_px[vi[ok], ui[ok]]
    return ok


def score(detected_points_m: np.ndarray, scene: FloorScene) -> PathScore:
    det = np.asarray(detected_points_m, np.float64).reshape(-1, 2)
    tapes = scene.all_tapes_m()
    if tapes:
        false = np.min([distance_to_polyline(det, t) for t in tapes], axis=0)
        max_false = float(false.max()) if len(det) else 0.0
    else:
        max_false = float("inf") if len(det) else 0.0
    if scene.path_m is None:
        return PathScore(float("nan"), float("nan"), float("nan"), max_false, 0)
    d = distance_to_polyline(det, scene.path_m)
    seen = visible(det, scene)
    samples = resample(scene.path_m)
    vis = visible(samples, scene)
    near = distance_to_polyline(samples[vis], det) <= NEAR_M if len(det) else np.zeros(vis.sum())
    return PathScore(
        mean_m=float(d[seen].mean()) if seen.any() else float("inf"),
        mean_all_m=float(d.mean()),
        within_3mm=float(near.mean()) if vis.any() else float("nan"),
        max_false_m=max_false,
        n_visible=int(vis.sum()),
    )
