"""Synthetic camera speed at 1280×720 on one core (target: ≤ 10 ms per frame, clean and
with motion blur).

Run: python benchmarks/bench_renderer.py [--repeats N]

Prints the median time per frame for each degradation setting, and its ratio to a
baseline of known cost measured in the same run on the same image: a 5×5 Gaussian blur
of a 1280×720 BGR frame (cv2.GaussianBlur), so results compare across machines.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import Pose, Twist
from wmrtrack.drivers.sim.synthetic_camera import Degradation, SyntheticScene

TARGET_MS = 10.0


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm up caches
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=60)
    args = parser.parse_args()
    cv2.setNumThreads(1)

    cam = CameraModel.looking_at(
        (0.0, -1.0, 2.5),
        tilt_rad=math.radians(20),
        focal_px=900,
        dist_coeffs=(-0.25, 0.08, 0.0005, -0.0003, -0.01),
    )
    t = np.linspace(0.0, 2.0 * math.pi, 400)
    path = np.column_stack([1.2 * np.cos(t), 0.7 * np.sin(t) + 0.3])
    settings = {
        "clean (robot, textured floor, tape)": Degradation(),
        "gain 0.8 + gradient 0.3": Degradation(gain=0.8, gradient=0.3),
        # 0.3 m/s: 8 sub-poses, on interleaved half grids, the marker at full supersampling
        "motion blur (0.3 m/s)": Degradation(motion_blur=True),
        "noise σ=3": Degradation(noise_sigma=3.0),
        "defocus blur σ=1 px": Degradation(blur_px=1.0),
        "JPEG q=85": Degradation(jpeg_quality=85),
        "all of the above": Degradation(3.0, 1.0, True, 1 / 60, 0.8, 0.3, 85),
        # what `wmrtrack sim` draws (data/default.toml [synthetic]), at this scene's 0.3 m/s
        "default sim's (noise 2, blur 0.6, motion)": Degradation(2.0, 0.6, True, 1 / 60),
    }

    base_img = SyntheticScene(cam, path, seed=0).render(None)[0]
    baseline = _median_ms(lambda i=0: cv2.GaussianBlur(base_img, (5, 5), 0), args.repeats)

    def pose(i: int) -> Pose:
        a = 0.05 * i
        return Pose(1.2 * math.cos(a), 0.7 * math.sin(a) + 0.3, a + math.pi / 2)

    rows = []
    for name, deg in settings.items():
        t0 = time.perf_counter()
        scene = SyntheticScene(cam, path, marker=MarkerSpec(size_m=0.08), degradation=deg, seed=0)
        setup_s = time.perf_counter() - t0
        twist = Twist(0.3, 0.4)
        ms = _median_ms(
            lambda i=0, s=scene, tw=twist: s.render(pose(i), i / 30.0, tw), args.repeats
        )
        rows.append((name, ms, ms / baseline, setup_s))
    empty = SyntheticScene(cam, path, seed=0)
    rows.insert(
        1,
        (
            "no robot (background copy)",
            _median_ms(lambda i=0: empty.render(None, i / 30.0), args.repeats),
            0.0,
            0.0,
        ),
    )
    rows[1] = (rows[1][0], rows[1][1], rows[1][1] / baseline, 0.0)

    print(f"1280x720, 1 thread, median of {args.repeats} frames")
    print(f"baseline cv2.GaussianBlur 5x5 on the frame: {baseline:.2f} ms")
    print(f"{'setting':38s} {'ms/frame':>9s} {'x baseline':>11s} {'scene setup s':>14s}")
    for name, ms, ratio, setup in rows:
        print(f"{name:38s} {ms:9.2f} {ratio:11.2f} {setup:14.2f}")
    for name, ms, ratio, _ in rows:
        if name.startswith(("clean", "motion blur")):
            verdict = "meets" if ms <= TARGET_MS else "MISSES"
            print(
                f"{name}: {ms:.2f} ms ({ratio:.2f}x baseline) "
                f"{verdict} the {TARGET_MS:.0f} ms target"
            )


if __name__ == "__main__":
    main()
