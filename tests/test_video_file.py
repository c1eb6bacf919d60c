"""VideoFileSource: every frame, in order, on the file's time axis; clear errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from wmrtrack.drivers.camera import CameraError
from wmrtrack.drivers.video_file import VideoFileSource


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(n)]


def _write(path: Path, images: list[np.ndarray], fps: float, fourcc: str) -> Path:
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*fourcc), fps, (w, h))
    assert writer.isOpened(), f"this OpenCV cannot write {fourcc}"
    for image in images:
        writer.write(image)
    writer.release()
    return path


def _all(source: VideoFileSource) -> list:
    frames = []
    while (f := source.read()) is not None:
        frames.append(f)
    return frames


@pytest.mark.parametrize(("n", "fps"), [(1, 30.0), (12, 25.0), (40, 7.5)])
def test_lossless_file_gives_every_frame_bit_identical_at_index_over_fps(tmp_path, n, fps) -> None:
    images = _images(n, seed=n)
    path = _write(tmp_path / "clip.mkv", images, fps, "FFV1")
    with VideoFileSource(path) as src:
        assert src.fps == pytest.approx(fps)
        assert src.size_px == (64, 48)
        frames = _all(src)
        assert src.read() is None  # stays exhausted
    assert [f.index for f in frames] == list(range(n))
    assert [f.t_s for f in frames] == pytest.approx([i / fps for i in range(n)])
    for f, image in zip(frames, images, strict=True):
        assert np.array_equal(f.image, image)


@pytest.mark.parametrize(("fps", "t0_s"), [(10.0, 0.0), (60.0, 2.5)])
def test_given_fps_and_start_time_override_the_container(tmp_path, fps, t0_s) -> None:
    path = _write(tmp_path / "clip.avi", _images(6), 25.0, "MJPG")
    frames = _all(VideoFileSource(path, fps=fps, t0_s=t0_s))
    assert [f.t_s for f in frames] == pytest.approx([t0_s + i / fps for i in range(6)])


def test_two_reads_of_a_lossy_file_are_identical(tmp_path) -> None:
    path = _write(tmp_path / "clip.avi", _images(10), 30.0, "MJPG")
    a, b = _all(VideoFileSource(path)), _all(VideoFileSource(path))
    assert len(a) == len(b) == 10
    for fa, fb in zip(a, b, strict=True):
        assert fa.t_s == fb.t_s and fa.index == fb.index
        assert np.array_equal(fa.image, fb.image)


def _not_a_video(tmp_path: Path) -> Path:
    p = tmp_path / "notes.avi"
    p.write_text("not a video\n" * 100)
    return p


def _empty(tmp_path: Path) -> Path:
    p = tmp_path / "empty.mp4"
    p.write_bytes(b"")
    return p


@pytest.mark.parametrize(
    ("make", "kwargs", "words"),
    [
        (lambda d: d / "missing.avi", {}, "no such file"),
        (lambda d: d, {}, "no such file"),  # a folder
        (_not_a_video, {}, "notes.avi"),
        (_empty, {}, "empty.mp4"),
        (lambda d: _write(d / "ok.avi", _images(2), 30.0, "MJPG"), {"fps": 0.0}, "positive"),
        (lambda d: _write(d / "ok.avi", _images(2), 30.0, "MJPG"), {"fps": -5.0}, "positive"),
    ],
    ids=["missing", "folder", "text", "empty", "zero-fps", "negative-fps"],
)
def test_unusable_files_raise_a_one_line_camera_error(tmp_path, make, kwargs, words) -> None:
    path = make(tmp_path)
    with pytest.raises(CameraError) as info:
        VideoFileSource(path, **kwargs)
    message = str(info.value)
    assert isinstance(info.value, OSError)
    assert "\n" not in message and words in message
