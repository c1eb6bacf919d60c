"""Cost of recording 1280×720 camera frames (app/recording.py), single core.

Prints, as medians over repeats, for png (zlib compression 1 and 3, the default "fast" png,
stored png) and jpg (quality 95):
- encode + atomic write of one frame [ms], and its ratio to cv2.imencode('.bmp') of the
  same image measured in the same run (the baseline: an encoder that only copies bytes);
- the frame's size on disk and the disk rate at 30 fps;
- through RecordingWriter: the time ``write_frame`` holds the loop [ms] (median and max),
  and the sustained rate of its writer thread [frames/s] (30 fps needs ≥ 30).

The test image is camera-like: a shaded floor with a fine texture, a dark tape line and
sensor noise (σ = 2 grey levels); png size depends strongly on noise, so a flat test image
would flatter it.

    python benchmarks/bench_recording.py [--repeats N] [--frames N]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.recording import RecordingWriter, _atomic_write_bytes, _make_encoder
from wmrtrack.drivers.interfaces import Frame

WIDTH, HEIGHT, FPS = 1280, 720, 30.0
# (label, RecordingWriter keyword arguments)
SETTINGS = [
    ("png c1, zlib", {"image_format": "png", "png_compression": 1, "png_fast": False}),
    ("png c3, zlib", {"image_format": "png", "png_compression": 3, "png_fast": False}),
    ("png c1, fast (default)", {"image_format": "png", "png_compression": 1}),
    ("png c0, stored", {"image_format": "png", "png_compression": 0}),
    ("jpg q95", {"image_format": "jpg", "jpeg_quality": 95}),
]


def camera_like_image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    shading = 150 - 40 * ((x - WIDTH / 2) ** 2 + (y - HEIGHT / 2) ** 2) / (WIDTH**2 / 4)
    texture = cv2.GaussianBlur(rng.normal(0, 12, (HEIGHT, WIDTH)).astype(np.float32), (0, 0), 1.5)
    grey = shading + texture
    tape = np.abs((y - HEIGHT / 2) - 120 * np.sin(x / 200)) < 12
    grey[tape] = 40
    bgr = np.dstack([grey * 0.95, grey, grey * 1.05]) + rng.normal(0, 2, (HEIGHT, WIDTH, 3))
    return np.clip(bgr, 0, 255).astype(np.uint8)


def _time_ms(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _writer_run(folder: Path, kw: dict, img: np.ndarray, n: int) -> tuple:
    writer = RecordingWriter(folder, max_queue=n + 1, **kw)
    calls = []
    t0 = time.perf_counter()
    for i in range(n):
        c0 = time.perf_counter()
        writer.write_frame(Frame(img, i / FPS, i), i / FPS)
        calls.append(time.perf_counter() - c0)
    stats = writer.close()
    wall = time.perf_counter() - t0
    assert stats.frames_written == n and stats.dropped_frames == 0
    return 1e3 * statistics.median(calls), 1e3 * max(calls), n / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15, help="timed frames per measurement")
    ap.add_argument("--frames", type=int, default=60, help="frames through RecordingWriter")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    img = camera_like_image()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        bmp_ms = _time_ms(lambda: cv2.imencode(".bmp", img), args.repeats)
        rows = []
        for k, (label, kw) in enumerate(SETTINGS):
            # the writer thread's own encoder, timed on this thread
            encode = _make_encoder(
                kw["image_format"],
                kw.get("jpeg_quality", 95),
                kw.get("png_compression", 1),
                kw.get("png_fast", True),
            )
            target = tmp_dir / f"one.{kw['image_format']}"

            def encode_write(encode=encode, target=target) -> None:
                _atomic_write_bytes(target, encode(img))

            enc_ms = _time_ms(encode_write, args.repeats)
            size_b = target.stat().st_size
            assert np.array_equal(cv2.imread(str(target), cv2.IMREAD_UNCHANGED), img) or (
                kw["image_format"] == "jpg"
            ), f"{label} is not lossless"
            call_ms, call_max_ms, rate = _writer_run(tmp_dir / f"rec{k}", kw, img, args.frames)
            rows.append((label, enc_ms, enc_ms / bmp_ms, size_b, call_ms, call_max_ms, rate))

    print(f"recording benchmark, {WIDTH}×{HEIGHT} BGR camera-like frame, single core")
    print(f"baseline cv2.imencode('.bmp'): {bmp_ms:.2f} ms (median of {args.repeats})")
    head = (
        f"{'format':24} {'enc+write ms':>12} {'× bmp':>7} {'KiB/frame':>10} {'MB/s @30':>9} "
        f"{'write_frame ms':>15} {'max ms':>7} {'writer fps':>11}"
    )
    print(head)
    for label, enc_ms, ratio, size_b, call_ms, call_max_ms, rate in rows:
        print(
            f"{label:24} {enc_ms:12.2f} {ratio:7.1f} {size_b / 1024:10.0f} "
            f"{size_b * FPS / 1e6:9.1f} {call_ms:15.3f} {call_max_ms:7.2f} {rate:11.1f}"
        )


if __name__ == "__main__":
    main()
