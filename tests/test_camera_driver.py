"""LiveCamera against a fake capture (timing, stalls, failures, settings) and a real file."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from wmrtrack.drivers.camera import CameraError, CameraSettings, LiveCamera, resolve_device


class FakeCapture:
    """A cv2.VideoCapture stand-in: frame k is a tiny image filled with k % 256.

    ``period_s`` paces grab() like a camera; ``decode_s`` makes retrieve() slow;
    ``stall_after`` frames grab() blocks until ``unstall`` is set; ``n_frames`` frames
    grab() fails (device gone); ``raise_after`` frames grab() raises cv2.error.
    """

    def __init__(
        self,
        *,
        opened: bool = True,
        period_s: float = 0.0,
        decode_s: float = 0.0,
        n_frames: int | None = None,
        stall_after: int | None = None,
        raise_after: int | None = None,
        ignored: frozenset[int] = frozenset(),
        defaults: dict[int, float] | None = None,
    ) -> None:
        self.opened = opened
        self.period_s, self.decode_s = period_s, decode_s
        self.n_frames, self.stall_after, self.raise_after = n_frames, stall_after, raise_after
        self.ignored = ignored
        self.props: dict[int, float] = dict(defaults or {})
        self.set_calls: list[tuple[int, float]] = []
        self.grab_times: list[float] = []
        self.count = 0
        self.unstall = threading.Event()
        self.released = threading.Event()
        self.opened_with: tuple[int | str, int] | None = None

    def isOpened(self) -> bool:  # OpenCV's camelCase
        return self.opened

    def set(self, prop: int, value: float) -> bool:
        self.set_calls.append((prop, value))
        if prop in self.ignored:
            return False
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        return self.props.get(prop, 0.0)

    def grab(self) -> bool:
        if self.stall_after is not None and self.count >= self.stall_after:
            self.unstall.wait()
            return False
        if self.raise_after is not None and self.count >= self.raise_after:
            raise cv2.error("VIDIOC_DQBUF: No such device")
        if self.n_frames is not None and self.count >= self.n_frames:
            return False
        time.sleep(self.period_s)
        self.grab_times.append(time.monotonic())
        self.count += 1
        return True

    def retrieve(self) -> tuple[bool, np.ndarray]:
        time.sleep(self.decode_s)
        return True, np.full((4, 6, 3), (self.count - 1) % 256, np.uint8)

    def release(self) -> None:
        self.released.set()


@pytest.fixture
def make_camera() -> Iterator:
    made: list[tuple[LiveCamera, FakeCapture]] = []

    def make(fake: FakeCapture, settings: CameraSettings | None = None, **kw) -> LiveCamera:
        def factory(source: int | str, api: int) -> FakeCapture:
            fake.opened_with = (source, api)
            return fake

        cam = LiveCamera(settings or CameraSettings(0, fps=30.0), capture_factory=factory, **kw)
        made.append((cam, fake))
        return cam

    yield make
    for cam, fake in made:
        fake.unstall.set()  # let a stalled grabber return so its thread ends
        cam.close()


@pytest.mark.parametrize(
    ("device", "source", "api"),
    [
        (0, 0, cv2.CAP_V4L2),
        (2, 2, cv2.CAP_V4L2),
        ("1", 1, cv2.CAP_V4L2),
        ("/dev/video3", "/dev/video3", cv2.CAP_V4L2),
        ("run.avi", "run.avi", cv2.CAP_ANY),
        ("rtsp://10.0.0.2/stream", "rtsp://10.0.0.2/stream", cv2.CAP_ANY),
    ],
)
def test_devices_map_to_v4l2_and_other_strings_pass_through(device, source, api) -> None:
    assert resolve_device(device) == (source, api)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 0},
        {"height": -480},
        {"fps": float("nan")},
        {"exposure_s": 0.0},
        {"buffer_size": 0},
        {"fourcc": "MJPEG"},
    ],
)
def test_impossible_settings_are_refused(kwargs) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        CameraSettings(0, **kwargs)


def test_a_camera_that_does_not_open_raises_a_one_line_camera_error(make_camera) -> None:
    fake = FakeCapture(opened=False)
    with pytest.raises(CameraError) as info:
        make_camera(fake)
    assert isinstance(info.value, OSError)
    assert "\n" not in str(info.value) and "camera 0" in str(info.value)
    assert fake.released.is_set()


@pytest.mark.parametrize("device", ["/nonexistent/run.avi", "/dev/video97"])
def test_real_capture_of_a_missing_device_raises_camera_error(device: str) -> None:
    with pytest.raises(CameraError, match="cannot open"):
        LiveCamera(CameraSettings(device))


def test_read_hands_out_the_newest_frame_and_counts_the_overwritten(make_camera) -> None:
    fake = FakeCapture(period_s=0.001)
    cam = make_camera(fake)
    assert cam.read(timeout_s=2.0) is not None
    time.sleep(0.1)  # a slow consumer: ~100 frames arrive meanwhile
    frame = cam.read(timeout_s=1.0)
    assert frame is not None
    grabbed_then = cam.frames_grabbed
    # newest, not the oldest queued one: at most a couple of frames behind the grabber
    assert frame.index >= grabbed_then - 3
    assert int(frame.image[0, 0, 0]) == frame.index % 256
    assert cam.frames_dropped >= 50
    cam.close()
    unread = cam.frames_grabbed - cam.frames_returned - cam.frames_dropped
    assert unread in (0, 1)


def test_each_frame_is_returned_once_and_read_times_out_without_a_new_one(make_camera) -> None:
    cam = make_camera(FakeCapture(period_s=0.05))
    first = cam.read(timeout_s=2.0)
    t0 = time.monotonic()
    again = cam.read(timeout_s=0.005)
    waited_s = time.monotonic() - t0
    assert first is not None and again is None
    assert waited_s < 0.03
    indices = [f.index for f in (cam.read(timeout_s=1.0) for _ in range(4)) if f is not None]
    assert len(indices) == 4 and indices == sorted(set(indices)) and indices[0] > first.index


def test_frames_are_stamped_at_grab_not_after_the_decode(make_camera) -> None:
    fake = FakeCapture(period_s=0.005, decode_s=0.03)
    cam = make_camera(fake, stall_timeout_s=1.0)
    frames = [cam.read(timeout_s=1.0) for _ in range(5)]
    for f in frames:
        assert f is not None
        assert abs(f.t_s - fake.grab_times[f.index]) < 0.01  # decode alone takes 0.03 s
    assert all(b.t_s > a.t_s for a, b in itertools.pairwise(frames))


def test_the_injected_clock_stamps_the_frames(make_camera) -> None:
    offset_s = 1000.0
    cam = make_camera(FakeCapture(period_s=0.002), clock=lambda: time.monotonic() + offset_s)
    before = time.monotonic() + offset_s
    frame = cam.read(timeout_s=1.0)
    after = time.monotonic() + offset_s
    assert frame is not None and before - 0.01 <= frame.t_s <= after


@pytest.mark.parametrize("stall_timeout_s", [0.05, 0.2])
def test_a_stalled_camera_is_reported_and_read_does_not_wait_for_it(
    make_camera, stall_timeout_s: float
) -> None:
    cam = make_camera(FakeCapture(period_s=0.01, stall_after=5), stall_timeout_s=stall_timeout_s)
    got = 0
    t_last = time.monotonic()
    while cam.read(timeout_s=5.0) is not None:
        got += 1
        t_last = time.monotonic()
    gave_up_after_s = time.monotonic() - t_last
    assert got >= 1
    assert stall_timeout_s * 0.8 <= gave_up_after_s < stall_timeout_s + 0.5
    assert cam.failure is not None and "stalled" in cam.failure
    assert cam.read(timeout_s=1.0) is None  # latched


def test_no_first_frame_is_a_stall_after_its_own_allowance(make_camera) -> None:
    cam = make_camera(FakeCapture(stall_after=0), first_frame_timeout_s=0.1)
    t0 = time.monotonic()
    assert cam.read(timeout_s=5.0) is None
    assert time.monotonic() - t0 < 1.0
    assert cam.failure is not None and "no first frame" in cam.failure


def test_stall_is_reported_by_failure_without_calling_read(make_camera) -> None:
    cam = make_camera(FakeCapture(stall_after=2), stall_timeout_s=0.05)
    assert cam.read(timeout_s=1.0) is not None
    assert cam.failure is None
    time.sleep(0.15)
    assert cam.failure is not None


@pytest.mark.parametrize(
    ("fake", "words"),
    [
        (FakeCapture(period_s=0.002, n_frames=4), "delivers no frames"),
        (FakeCapture(period_s=0.002, raise_after=4), "No such device"),
    ],
    ids=["unplugged", "raises"],
)
def test_a_camera_that_disappears_is_reported_and_released(make_camera, fake, words) -> None:
    cam = make_camera(fake, stall_timeout_s=10.0)
    t0 = time.monotonic()
    while cam.read(timeout_s=10.0) is not None:
        pass
    assert time.monotonic() - t0 < 2.0  # told at once, not after the 10 s stall allowance
    assert cam.failure is not None and words in cam.failure and "\n" not in cam.failure
    assert fake.released.wait(1.0)


def test_close_returns_even_while_the_grabber_is_stuck_in_the_driver(make_camera) -> None:
    fake = FakeCapture(stall_after=1)
    cam = make_camera(fake, stall_timeout_s=10.0)
    assert cam.read(timeout_s=1.0) is not None
    t0 = time.monotonic()
    cam.close(timeout_s=0.1)
    assert time.monotonic() - t0 < 0.5
    assert cam.read(timeout_s=1.0) is None and cam.failure is None  # closed, not failed
    fake.unstall.set()
    assert fake.released.wait(1.0)  # released once the stuck grab returns


@pytest.mark.parametrize(
    ("exposure_s", "auto", "exposure"), [(None, 3.0, None), (0.01, 1.0, 100.0)]
)
def test_settings_reach_v4l2_in_order_with_exposure_in_its_units(
    make_camera, exposure_s, auto, exposure
) -> None:
    fake = FakeCapture(period_s=0.01)
    settings = CameraSettings(0, 1280, 720, 30.0, exposure_s, fourcc="MJPG")
    cam = make_camera(fake, settings)
    props = [p for p, _ in fake.set_calls]
    order = [cv2.CAP_PROP_FOURCC, cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FPS]
    assert [props.index(p) for p in order] == sorted(props.index(p) for p in order)
    assert fake.props[cv2.CAP_PROP_FRAME_WIDTH] == 1280
    assert fake.props[cv2.CAP_PROP_FRAME_HEIGHT] == 720
    assert fake.props[cv2.CAP_PROP_BUFFERSIZE] == 1
    assert fake.props[cv2.CAP_PROP_AUTO_EXPOSURE] == auto
    assert fake.props.get(cv2.CAP_PROP_EXPOSURE) == exposure
    assert cam.warnings == []
    assert fake.opened_with == (0, cv2.CAP_V4L2)


def test_settings_the_camera_ignores_become_warnings(make_camera) -> None:
    ignored = frozenset({cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT, cv2.CAP_PROP_FPS})
    defaults = {cv2.CAP_PROP_FRAME_WIDTH: 640.0, cv2.CAP_PROP_FRAME_HEIGHT: 480.0}
    defaults[cv2.CAP_PROP_FPS] = 15.0
    fake = FakeCapture(period_s=0.01, ignored=ignored, defaults=defaults)
    cam = make_camera(fake, CameraSettings(0, 1280, 720, 30.0, None))
    text = " | ".join(cam.warnings)
    assert "asked 1280×720 px, got 640×480 px" in text and "asked 30 fps, got 15 fps" in text


@pytest.mark.parametrize(
    ("asked_fps", "device_fps", "expected_s"),
    [(60.0, 0.0, 3 / 60), (None, 25.0, 3 / 25), (None, 0.0, 0.5)],
)
def test_default_stall_timeout_is_three_frame_periods(
    make_camera, asked_fps, device_fps, expected_s
) -> None:
    fake = FakeCapture(period_s=0.01, defaults={cv2.CAP_PROP_FPS: device_fps})
    cam = make_camera(fake, CameraSettings(0, fps=asked_fps))
    assert cam.stall_timeout_s == pytest.approx(expected_s)


def _write_video(path: Path, n: int, fps: float = 30.0) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (64, 48))
    assert writer.isOpened()
    for k in range(n):
        writer.write(np.full((48, 64, 3), 8 * k, np.uint8))
    writer.release()


def test_a_real_video_file_through_cv2_grabs_every_frame_and_ends_reported(tmp_path) -> None:
    path = tmp_path / "clip.avi"
    _write_video(path, 30)
    with LiveCamera(CameraSettings(str(path)), stall_timeout_s=5.0) as cam:
        got = []
        while (f := cam.read(timeout_s=5.0)) is not None:
            got.append(f)
            time.sleep(0.005)  # slower than the file decodes: frames get overwritten
        assert cam.frames_grabbed == 30
        assert got and [f.index for f in got] == sorted({f.index for f in got})
        assert got[0].image.shape == (48, 64, 3)
        assert cam.frames_returned + cam.frames_dropped in (29, 30)
        assert cam.failure is not None and "end of stream" in cam.failure


@pytest.mark.hardware
@pytest.mark.skipif(not Path("/dev/video0").exists(), reason="no camera at /dev/video0")
def test_a_real_camera_delivers_fresh_frames_at_its_rate() -> None:
    settings = CameraSettings(0, 640, 480, 30.0, None)
    with LiveCamera(settings) as cam:
        frames = [cam.read(timeout_s=3.0) for _ in range(45)]
        assert all(f is not None for f in frames), cam.failure
        intervals_s = np.diff([f.t_s for f in frames[15:]])  # skip the start-up frames
        fps = 1.0 / float(np.median(intervals_s))
        assert cam.failure is None
        assert 0.5 * 30.0 < fps < 1.5 * 30.0, cam.warnings


class BufferStampedCapture(FakeCapture):
    """A V4L2 capture whose CAP_PROP_POS_MSEC is each buffer's timestamp, ``age_s`` before
    the grab returns (on CLOCK_MONOTONIC, as the V4L2 backend reports it)."""

    def __init__(self, age_s: float | None, **kw) -> None:
        super().__init__(**kw)
        self.age_s = age_s

    def grab(self) -> bool:
        ok = super().grab()
        if self.age_s is None:
            self.props[cv2.CAP_PROP_POS_MSEC] = 33.3 * self.count  # a file's position, not a time
        else:
            self.props[cv2.CAP_PROP_POS_MSEC] = (time.monotonic() - self.age_s) * 1e3
        return ok


def test_a_v4l2_buffer_timestamp_dates_the_frame(make_camera) -> None:
    fake = BufferStampedCapture(0.08, period_s=0.01)
    cam = make_camera(fake, stall_timeout_s=1.0, latency_s=0.5)  # the latency is not used
    frames = [cam.read(timeout_s=1.0) for _ in range(4)]
    for f in frames:
        assert f is not None
        assert f.t_grab_s - f.t_s == pytest.approx(0.08, abs=0.005)
        assert abs(f.t_grab_s - fake.grab_times[f.index]) < 0.01
    assert "V4L2" in cam.timestamp_source and cam.buffer_timestamps >= 4


def test_without_a_plausible_buffer_timestamp_the_latency_is_subtracted(make_camera) -> None:
    cam = make_camera(BufferStampedCapture(None, period_s=0.01), stall_timeout_s=1.0, latency_s=0.1)
    frame = cam.read(timeout_s=1.0)
    assert frame is not None
    assert frame.t_grab_s - frame.t_s == pytest.approx(0.1, abs=1e-9)
    assert cam.timestamp_source == "grab time - latency_s" and cam.buffer_timestamps == 0


def test_latency_out_of_range_is_refused(make_camera) -> None:
    with pytest.raises(ValueError, match="latency"):
        make_camera(FakeCapture(), latency_s=-0.01)


@pytest.mark.hardware
def test_a_real_v4l2_camera_stamps_its_buffers() -> None:
    """On a real camera: the buffer timestamps are on our clock, a few frames before the grab."""
    if not Path("/dev/video0").exists():
        pytest.skip("no camera at /dev/video0")
    with LiveCamera(CameraSettings("/dev/video0")) as cam:
        frames = [cam.read(timeout_s=3.0) for _ in range(10)]
    frames = [f for f in frames if f is not None]
    assert frames and "V4L2" in cam.timestamp_source
    ages = [f.t_grab_s - f.t_s for f in frames]
    assert all(0.0 <= a < 0.5 for a in ages), ages
