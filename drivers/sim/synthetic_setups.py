"""Standard synthetic scenes for measuring vision: the camera set-ups, degradation levels,
path layout and robot poses that the vision test suite and benchmarks/bench_vision.py share
(issue 4: camera 1.5–3 m, tilt 0–30°, realistic distortion; clean, mild, medium, hard)."""

from __future__ import annotations

import math

import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.control.path import Arc, Line, ReferencePath
from wmrtrack.control.types import Pose
from wmrtrack.drivers.sim.synthetic_camera import Degradation

LEVELS = {
    "clean": Degradation(),
    "mild": Degradation(noise_sigma=2.0, blur_px=0.6),
    "medium": Degradation(noise_sigma=4.0, blur_px=1.0, gradient=0.3, jpeg_quality=90),
    "hard": Degradation(noise_sigma=8.0, blur_px=1.4, gradient=0.5, gain=0.7, jpeg_quality=75),
}

# (height m, tilt deg, distortion, focal px)
SETUPS = {
    "1.5m-down": (1.5, 0.0, (-0.28, 0.09, 0.0005, -0.0005, -0.01), 800.0),
    "2.2m-15deg": (2.2, 15.0, (-0.30, 0.10, 0.001, -0.001, 0.0), 1000.0),
    "3m-30deg": (3.0, 30.0, (-0.25, 0.08, 0.0, 0.0, 0.0), 1300.0),
}


def make_camera(setup: str) -> CameraModel:
    height, tilt_deg, dist, focal = SETUPS[setup]
    tilt = math.radians(tilt_deg)
    # look at the floor origin
    return CameraModel.looking_at(
        (0.0, -height * math.tan(tilt), height), tilt_rad=tilt, dist_coeffs=dist, focal_px=focal
    )


def _view_box(camera: CameraModel) -> tuple[float, float, float]:
    """Origin (x0, y0) [m] and scale k [m] of a 1 × 0.8 k box in the central ~70 % of the view."""
    w, h = camera.image_size
    box = camera.intersect_plane(
        np.array([[0.2 * w, 0.8 * h], [0.8 * w, 0.8 * h], [0.2 * w, 0.2 * h], [0.8 * w, 0.2 * h]])
    )
    span_x = min(box[1, 0] - box[0, 0], box[3, 0] - box[2, 0])
    span_y = min(box[2, 1] - box[0, 1], box[3, 1] - box[1, 1])
    k = min(span_x / 1.0, span_y / 0.8)
    return float(box[:, 0].mean()) - 0.5 * k, float(box[:, 1].mean()) - 0.4 * k, k


def view_path(camera: CameraModel) -> ReferencePath:
    """An S-shaped path scaled to lie inside the central ~70 % of the view."""
    x0, y0, k = _view_box(camera)
    return ReferencePath.from_segments(
        (x0, y0),
        0.0,
        [Line(0.25 * k), Arc(0.3 * k, math.pi / 2), Arc(0.25 * k, -math.pi / 2), Line(0.2 * k)],
    )


def arc_ends_path(camera: CameraModel) -> ReferencePath:
    """An S-shaped path that starts and ends on arcs, where a rounded tape end would show."""
    x0, y0, k = _view_box(camera)
    return ReferencePath.from_segments(
        (x0 + 0.1 * k, y0),
        0.0,
        [Arc(0.3 * k, math.pi / 2), Line(0.15 * k), Arc(0.25 * k, -math.pi / 2)],
    )


def poses_over_view(camera: CameraModel, n: int, seed: int) -> list[Pose]:
    """Marker centres spread over the image, a third of them near a border (≤ 30 px)."""
    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    out = []
    while len(out) < n:
        if len(out) % 3 == 0:
            side = rng.integers(4)
            u = rng.uniform(30, w - 30) if side < 2 else (45.0 if side == 2 else w - 45.0)
            v = rng.uniform(30, h - 30) if side >= 2 else (45.0 if side == 0 else h - 45.0)
        else:
            u, v = rng.uniform(60, w - 60), rng.uniform(60, h - 60)
        p = camera.intersect_plane(np.array([[u, v]]), 0.15)[0]
        out.append(Pose(float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi))))
    return out
