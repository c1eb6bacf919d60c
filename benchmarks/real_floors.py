"""Path detection on the real-floor scenes (drivers/sim/floor_scenes.py), one table.

Run: python benchmarks/real_floors.py [--overlays DIR] [NAME ...]

Per scene, as tests/test_real_floors.py scores it (default config, the marker located first,
its pose or else the scene's start point as the start): expectation, outcome (ok / FAIL and
the detector's result or error message), mean distance of the seen detected points to the
true centreline [mm], % of the visible true centreline within 3 mm of the detection, the
largest distance of a detected point from every true tape [mm], the marker's position and
heading error, render and path-detection time [ms].
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from path_scoring import score

from wmrtrack.app.config import load_config
from wmrtrack.app.perception import Perception
from wmrtrack.control.types import wrap_angle
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.sim.floor_scenes import SCENE_NAMES, floor_scene
from wmrtrack.vision.path_line import PathDetectionError

MEAN_MAX_M, WITHIN_MIN, FALSE_MAX_M = 1e-3, 0.95, 0.019


def run(name: str, overlays: Path | None) -> dict:
    scene = floor_scene(name)
    cfg = load_config(None, [])
    perception = Perception(scene.camera, cfg)
    det = perception.locate(Frame(scene.image, t_s=0.0, index=0)).detection
    marker = "hidden" if not scene.marker_detectable else "missed"
    if det is not None and scene.pose is not None:
        pos = math.hypot(det.pose.x_m - scene.pose.x_m, det.pose.y_m - scene.pose.y_m)
        head = abs(math.degrees(wrap_angle(det.pose.heading_rad - scene.pose.heading_rad)))
        marker = f"{1e3 * pos:.3f} mm {head:.3f}°"
    elif det is not None:
        marker = "FALSE marker"
    near = (det.pose.x_m, det.pose.y_m) if det is not None else scene.start_xy_m
    row = dict(name=name, expect=scene.expectation, marker=marker, render_ms=1e3 * scene.render_s)
    t0 = time.perf_counter()
    try:
        line = perception.find_path(scene.image, near, robot_in_view=True)
        error = None
    except PathDetectionError as exc:
        line, error = None, str(exc)
    row["detect_ms"] = 1e3 * (time.perf_counter() - t0)
    row["mean"] = row["within"] = row["false"] = math.nan
    if line is not None:
        s = score(line.points_m, scene)
        row.update(mean=1e3 * s.mean_m, within=100 * s.within_3mm, false=1e3 * s.max_false_m)
        if overlays is not None:
            img = scene.image.copy()
            px = scene.camera.project(
                np.column_stack([line.points_m, np.zeros(len(line.points_m))])
            )
            cv2.polylines(img, [np.round(px).astype(np.int32)], False, (0, 255, 0), 1)
            cv2.imwrite(str(overlays / f"{name}.png"), img)
    if scene.expectation == "path":
        ok = (
            line is not None
            and row["mean"] <= 1e3 * MEAN_MAX_M
            and row["within"] >= 100 * WITHIN_MIN
            and row["false"] <= 1e3 * FALSE_MAX_M
        )
        row["outcome"] = ("ok" if ok else "FAIL") + (f": {error}" if error else ": path")
    elif scene.expectation == "no_path":
        row["outcome"] = "ok: " + error if error else "FAIL: a path was found"
    else:
        ok = error is not None and "near" in error
        row["outcome"] = ("ok: " if ok else "FAIL: ") + (error or "a path was found")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenes (default: all)")
    ap.add_argument("--overlays", type=Path, help="write each detected path over its image here")
    args = ap.parse_args()
    if args.overlays:
        args.overlays.mkdir(parents=True, exist_ok=True)
    names = args.names or list(SCENE_NAMES)
    print(
        f"{'scene':<20} {'expect':<9} {'mean mm':>7} {'≤3mm %':>7} {'false mm':>8} "
        f"{'detect ms':>9} {'render ms':>9}  {'marker':<18} outcome"
    )
    passed = 0
    for name in names:
        r = run(name, args.overlays)
        passed += r["outcome"].startswith("ok")
        print(
            f"{r['name']:<20} {r['expect']:<9} {r['mean']:>7.2f} {r['within']:>7.1f} "
            f"{r['false']:>8.1f} {r['detect_ms']:>9.1f} {r['render_ms']:>9.0f}  "
            f"{r['marker']:<18} {r['outcome']}"
        )
    print(f"{passed}/{len(names)} scenes as expected")


if __name__ == "__main__":
    main()
