"""Recording folder: round trip, a loop that never blocks on the disk, damaged recordings, and
a recording process killed with SIGKILL whose frames and log are read back."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from wmrtrack.app.recording import (
    FRAMES_CSV,
    RecordingError,
    RecordingReader,
    RecordingWriter,
)
from wmrtrack.app.runlog import read_run_log
from wmrtrack.drivers.interfaces import Frame

# Shared by the tests and the child process of the kill test: frame i's image and times.
IMAGE_CODE = r"""
import numpy as np
DT_S = 1.0 / 30.0
def image(i, shape=(240, 320, 3)):
    # camera-like: smooth shading that moves with i, plus sensor noise
    rng = np.random.default_rng(1000 + i)
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]]
    base = np.dstack([64 + 0.3 * x + i, 80 + 0.4 * y, 128 + 0.2 * (x - y)])[..., : shape[2]]
    return np.clip(base + rng.normal(0.0, 3.0, shape), 0, 255).astype(np.uint8)
def t_capture_s(i):
    return 12.5 + i * DT_S
def t_processed_s(i):
    return t_capture_s(i) + 0.004
"""
_ns: dict = {}
exec(IMAGE_CODE, _ns)
image, t_capture_s, t_processed_s = _ns["image"], _ns["t_capture_s"], _ns["t_processed_s"]


def _record(folder: Path, images: list[np.ndarray], **kw) -> RecordingWriter:
    writer = RecordingWriter(folder, **kw)
    for i, img in enumerate(images):
        assert writer.write_frame(Frame(img, t_capture_s(i), 10 + i), t_processed_s(i))
    writer.close()
    return writer


def _psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float(10 * np.log10(255.0**2 / mse)) if mse > 0 else float("inf")


@pytest.mark.parametrize(
    ("shape", "dtype"),
    [((48, 64, 3), np.uint8), ((48, 64), np.uint8), ((30, 20), np.uint16), ((7, 5, 4), np.uint8)],
    ids=["bgr", "gray", "gray16", "bgra"],
)
@pytest.mark.parametrize(("png_compression", "png_fast"), [(0, True), (1, True), (9, False)])
def test_png_round_trip_is_bit_identical_with_times(
    tmp_path, shape, dtype, png_compression, png_fast
):
    rng = np.random.default_rng(3)
    images = [rng.integers(0, np.iinfo(dtype).max, shape, dtype=dtype) for _ in range(5)]
    images[0][:] = 7  # flat images take other filter paths than noise
    kw = {"png_compression": png_compression, "png_fast": png_fast}
    writer = _record(tmp_path / "rec", images, **kw)
    assert writer.stats().frames_written == 5 and writer.stats().dropped_frames == 0
    reader = RecordingReader(tmp_path / "rec")
    frames = list(reader.frames())
    assert len(frames) == len(reader) == 5 and reader.complete
    for i, (f, img) in enumerate(zip(frames, images, strict=True)):
        assert f.image.dtype == img.dtype and np.array_equal(f.image, img)
        assert f.t_s == t_capture_s(i) and f.index == 10 + i  # repr round trip: exact
    times = reader.frame_times()
    assert times.t_processed_s.tolist() == [t_processed_s(i) for i in range(5)]
    assert times.index.tolist() == list(range(10, 15))


def test_numpy_scalars_are_written_as_numbers(tmp_path) -> None:
    """A pose or time that is a numpy scalar (vision's arithmetic makes them) reads back
    exactly: repr(np.float64) is "np.float64(…)" under numpy 2, which no reader parses."""
    from wmrtrack.control.types import Pose

    writer = RecordingWriter(tmp_path / "rec")
    pose = Pose(np.float64(0.25), np.float64(-1.0 / 3.0), np.float64(0.1))
    frame = Frame(image(0), np.float64(12.5), 3)
    assert writer.write_frame(frame, np.float64(12.504), pose)
    writer.close()
    reader = RecordingReader(tmp_path / "rec")
    (row,) = reader.rows
    assert row.pose == Pose(0.25, -1.0 / 3.0, 0.1)
    assert row.t_capture_s == 12.5 and row.t_processed_s == 12.504


def test_jpg_round_trip_keeps_the_image_close(tmp_path) -> None:
    images = [image(i, (120, 160, 3)) for i in range(3)]
    _record(tmp_path / "rec", images, image_format="jpg", jpeg_quality=95)
    frames = list(RecordingReader(tmp_path / "rec").frames())
    assert len(frames) == 3
    psnr_db = [_psnr_db(f.image, img) for f, img in zip(frames, images, strict=True)]
    assert min(psnr_db) > 36.0  # the sensor noise itself is ~38.6 dB
    assert sorted(p.suffix for p in (tmp_path / "rec" / "frames").iterdir()) == [".jpg"] * 3


@pytest.mark.parametrize(
    ("small", "large"),
    [
        ({"image_format": "jpg", "jpeg_quality": 60}, {"image_format": "jpg", "jpeg_quality": 95}),
        ({"png_compression": 9}, {"png_compression": 0}),
    ],
    ids=["jpeg-quality", "png-compression"],
)
def test_encoder_settings_reach_the_encoder(tmp_path, small, large) -> None:
    sizes = []
    for name, kw in (("small", small), ("large", large)):
        _record(tmp_path / name, [image(0)], **kw)
        sizes.append(next((tmp_path / name / "frames").iterdir()).stat().st_size)
    assert sizes[0] < 0.9 * sizes[1]


@dataclasses.dataclass(frozen=True)
class _Cfg:
    fps: float
    gains: tuple[float, ...]


def test_side_files_round_trip(tmp_path) -> None:
    calib = tmp_path / "calib.json"
    calib.write_text('{"fx": 900.0}')
    writer = RecordingWriter(tmp_path / "rec")
    writer.write_json("config", {"camera": _Cfg(30.0, (0.5, 1000.0)), "k": np.float64(2.5)})
    writer.copy_file(calib, "calibration.json")
    writer.close()
    reader = RecordingReader(tmp_path / "rec")
    assert reader.config() == {"camera": {"fps": 30.0, "gains": [0.5, 1000.0]}, "k": 2.5}
    assert reader.read_json("calibration") == {"fx": 900.0}
    assert set(reader.versions()) >= {"python", "numpy", "cv2", "wmrtrack", "platform"}
    assert reader.versions()["cv2"] == cv2.__version__
    assert len(reader) == 0 and list(reader.frames()) == [] and not reader.has_log
    assert reader.read_json("missing") is None


def test_a_slow_disk_never_blocks_write_frame_it_drops(tmp_path) -> None:
    def slow_encode(img: np.ndarray) -> bytes:
        time.sleep(0.05)
        return cv2.imencode(".png", img)[1].tobytes()

    writer = RecordingWriter(tmp_path / "rec", max_queue=4, encode=slow_encode)
    img = np.zeros((720, 1280, 3), np.uint8)
    calls_s = []
    for i in range(60):
        t0 = time.perf_counter()
        writer.write_frame(Frame(img, i / 30, i), i / 30)
        calls_s.append(time.perf_counter() - t0)
        time.sleep(0.002)
    stats = writer.close()
    assert statistics.median(calls_s) < 0.002  # a 1280×720 copy, no waiting on the 50 ms encode
    assert max(calls_s) < 0.025  # well under one encode even with scheduler noise
    assert stats.dropped_frames > 30 and stats.frames_written >= 4
    assert stats.frames_written + stats.dropped_frames == 60
    assert len(RecordingReader(tmp_path / "rec")) == stats.frames_written


def test_write_errors_are_counted_not_raised(tmp_path) -> None:
    def broken(img: np.ndarray) -> bytes:
        raise ValueError("encoder exploded")

    writer = RecordingWriter(tmp_path / "rec", encode=broken)
    for i in range(3):
        writer.write_frame(Frame(np.zeros((4, 4), np.uint8), i, i), i)
    stats = writer.close()
    assert stats.failed_frames == 3 and stats.frames_written == 0
    assert stats.error is not None and "encoder exploded" in stats.error
    marker = json.loads((tmp_path / "rec" / "recording.json").read_text())
    assert marker["closed"] is True and marker["failed_frames"] == 3


def test_the_caller_may_reuse_its_buffer_after_write_frame(tmp_path) -> None:
    writer = RecordingWriter(tmp_path / "rec")
    buf = np.zeros((16, 16), np.uint8)
    for i in range(4):
        buf[:] = 50 * i
        writer.write_frame(Frame(buf, i, i), i)
    writer.close()
    values = [int(f.image[0, 0]) for f in RecordingReader(tmp_path / "rec").frames()]
    assert values == [0, 50, 100, 150]


def _frames_rec(tmp_path: Path, n: int = 8) -> Path:
    _record(tmp_path / "rec", [image(i, (24, 32, 3)) for i in range(n)])
    return tmp_path / "rec"


def _delete(folder: Path, k: int) -> None:
    (folder / "frames" / f"{k:06d}.png").unlink()


def _garble(folder: Path, k: int) -> None:
    (folder / "frames" / f"{k:06d}.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")


@pytest.mark.parametrize("damage", [_delete, _garble], ids=["missing", "undecodable"])
def test_a_damaged_last_frame_ends_the_sequence_there_without_raising(tmp_path, damage) -> None:
    folder = _frames_rec(tmp_path)
    damage(folder, 7)
    source = RecordingReader(folder).frames()
    frames = list(source)
    assert [f.index for f in frames] == list(range(10, 17))
    assert source.stopped_early is not None and "000007.png" in source.stopped_early
    assert source.read() is None


@pytest.mark.parametrize("damage", [_delete, _garble], ids=["missing", "undecodable"])
@pytest.mark.parametrize("k", [0, 3])
def test_a_damaged_frame_before_the_last_is_an_error_naming_it(tmp_path, damage, k) -> None:
    # the writer lists a frame only once its file is in place: this is damage, not a kill
    folder = _frames_rec(tmp_path)
    damage(folder, k)
    source = RecordingReader(folder).frames()
    with pytest.raises(RecordingError, match=f"{k:06d}.png"):
        list(source)


@pytest.mark.parametrize("tail", ["18,13.1", "18", "x,y,z,w\n", "18,nan,1.0,frames/x.png\n"])
def test_a_torn_or_bad_last_row_is_dropped(tmp_path, tail: str) -> None:
    folder = _frames_rec(tmp_path)
    with open(folder / FRAMES_CSV, "a") as fh:
        fh.write(tail)
    (folder / "frames" / ".000008.png.tmp").write_bytes(b"half an image")
    reader = RecordingReader(folder)
    assert len(reader) == 8 and len(list(reader.frames())) == 8


def test_a_folder_that_is_not_a_recording_raises_one_line(tmp_path) -> None:
    (tmp_path / "plain").mkdir()
    (tmp_path / "badhdr").mkdir()
    (tmp_path / "badhdr" / FRAMES_CSV).write_text("a,b\n1,2\n")
    for folder in (tmp_path / "plain", tmp_path / "nope", tmp_path / "badhdr"):
        with pytest.raises(RecordingError) as info:
            RecordingReader(folder)
        assert isinstance(info.value, ValueError) and "\n" not in str(info.value)


def test_a_recording_is_never_overwritten(tmp_path) -> None:
    _frames_rec(tmp_path, 2)
    with pytest.raises(RecordingError, match="already holds a recording"):
        RecordingWriter(tmp_path / "rec")


@pytest.mark.parametrize(
    "kwargs",
    [{"image_format": "bmp"}, {"jpeg_quality": 101}, {"png_compression": -1}, {"max_queue": 0}],
)
def test_bad_writer_settings_raise(tmp_path, kwargs) -> None:
    with pytest.raises(RecordingError):
        RecordingWriter(tmp_path / "rec", **kwargs)


# ---------------------------------------------------------------------- the kill test

CHILD = (
    IMAGE_CODE
    + r"""
import dataclasses, sys, time
from wmrtrack.app.loop import TickRecord
from wmrtrack.app.recording import RecordingWriter
from wmrtrack.app.runlog import RunLogWriter
from wmrtrack.drivers.interfaces import Frame

folder, fmt = sys.argv[1], sys.argv[2]
writer = RecordingWriter(folder, image_format=fmt)
writer.write_json("config", {"camera": {"fps": 30.0}, "seed": 7})
log = RunLogWriter(writer.log_path)
names = [f.name for f in dataclasses.fields(TickRecord)]
i = 0
while True:  # never closes: only SIGKILL ends it
    writer.write_frame(Frame(image(i), t_capture_s(i), i), t_processed_s(i))
    row = {n: float(i) for n in names}
    row.update(t_s=t_capture_s(i), phase="track")
    log(TickRecord(**row))
    i += 1
    time.sleep(0.003)
"""
)


def _rows_on_disk(folder: Path) -> int:
    try:
        return (folder / FRAMES_CSV).read_text().count("\n") - 1
    except FileNotFoundError:
        return -1


@pytest.mark.parametrize(
    ("fmt", "kill_after", "delay_s"), [("png", 3, 0.0), ("png", 25, 0.007), ("jpg", 12, 0.013)]
)
def test_a_recording_killed_with_sigkill_reads_back_to_the_kill(tmp_path, fmt, kill_after, delay_s):
    folder = tmp_path / "rec"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(folder), fmt])
    try:
        deadline = time.monotonic() + 60.0
        while _rows_on_disk(folder) < kill_after:
            assert child.poll() is None, "the recording process died by itself"
            assert time.monotonic() < deadline, "the recording process wrote too slowly"
            time.sleep(0.005)
        time.sleep(delay_s)  # land the kill at different points of the writer's cycle
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL

    reader = RecordingReader(folder)
    assert not reader.complete  # never closed
    assert len(reader) >= kill_after
    source = reader.frames()
    frames = list(source)
    assert source.stopped_early is None  # every listed frame is on disk, whole
    assert len(frames) == len(reader)
    indices = [f.index for f in frames]
    assert indices == sorted(set(indices))  # gaps are frames dropped by a busy writer
    for f in frames:
        assert f.t_s == t_capture_s(f.index)
        if fmt == "png":
            assert np.array_equal(f.image, image(f.index))
        else:
            assert _psnr_db(f.image, image(f.index)) > 36.0
    times = reader.frame_times()
    assert times.t_processed_s.tolist() == [t_processed_s(i) for i in indices]
    assert reader.config() == {"camera": {"fps": 30.0}, "seed": 7}

    assert reader.has_log
    log = read_run_log(reader.log_path)
    n = len(log["t_s"])
    assert n >= indices[-1]  # the loop logs each tick before the writer gets to its frame
    assert log["t_s"].tolist() == [t_capture_s(i) for i in range(n)]
    assert log["x_m"].tolist() == [float(i) for i in range(n)]
    assert set(log["phase"]) == {"track"}
