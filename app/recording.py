"""Run recordings that stay readable when the process is killed mid-run.

Layout of a recording folder::

    recording.json        format marker; rewritten at close with counts and "closed": true
    frames/000000.png     one image per recorded frame (png lossless, or jpg)
    frames.csv            index, t_capture_s, t_processed_s, file, x_m, y_m, heading_rad —
                          one row per frame the loop processed: the pose it measured (empty
                          without a marker), and the image (file empty: dropped, see below)
    log.csv               the per-tick run log (app/runlog.py), written by the loop
    versions.json         python, numpy, cv2, wmrtrack, platform
    config.json, ...      whatever the app adds with write_json / copy_file

Why it survives SIGKILL: each image goes to a temp file that ``os.replace`` renames into
place (atomic on POSIX), and only then is its row appended to frames.csv and flushed. So a
row never names a half-written image; at worst the kill tears the last row, which the reader
drops, or leaves a stray temp file, which it ignores. Flushing hands the bytes to the OS,
which keeps them across a process kill; surviving power loss would need an fsync per frame,
which costs more than the frame period, so only ``close()`` fsyncs.

Why a writer thread: encoding a 1280×720 png takes longer than the control loop can wait
(benchmarks/bench_recording.py). ``write_frame`` only queues the frame; when the queue is
full the image is dropped and counted, so a live loop never blocks on the disk — but its row
is still written, with the pose the loop measured on it, so that a replay feeds that pose to
the loop at the same moment and a recording passes its own ``replay --check`` even with
dropped frames (they are re-measured by nobody; everything else is). On simulated
time nothing is gained by dropping (the simulator can simply wait for the writer) and a
recording with holes can never pass its own ``replay --check``: there ``block_when_full``
makes ``write_frame`` wait for room instead. cv2.imencode
releases the GIL, so the encoding runs on another core.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import itertools
import json
import math
import os
import platform
import queue
import shutil
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from wmrtrack.app.config import short_repr
from wmrtrack.app.version import program_version
from wmrtrack.control.types import Pose
from wmrtrack.drivers.interfaces import Frame

FORMAT_NAME = "wmrtrack-recording"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
MARKER_FILE = "recording.json"
FRAMES_CSV = "frames.csv"
FRAMES_DIR = "frames"
LOG_FILE = "log.csv"
FRAME_FIELDS = ("index", "t_capture_s", "t_processed_s", "file", "x_m", "y_m", "heading_rad")
FRAME_FIELDS_V1 = FRAME_FIELDS[:4]  # before dropped frames kept their pose
_WAIT_POLL_S = 0.1  # [s] a waiting write_frame checks this often that the writer still lives

ImageFormat = Literal["png", "jpg"]
Encoder = Callable[[np.ndarray], bytes]


class RecordingError(ValueError):
    """A folder that is not a (readable) recording, or a bad recording request."""


@dataclass(frozen=True)
class RecordingStats:
    """What a writer did: frames on disk, frames dropped because the queue was full, frames
    that failed to encode or write, and the first such error."""

    frames_written: int
    dropped_frames: int
    failed_frames: int
    error: str | None


@dataclass(frozen=True)
class FrameTimes:
    """Per-frame columns of frames.csv, shape (n,) each."""

    index: np.ndarray
    t_capture_s: np.ndarray
    t_processed_s: np.ndarray


def versions() -> dict[str, str]:
    """Versions of what produced a recording."""
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cv2": cv2.__version__,
        "wmrtrack": program_version(),
        "platform": platform.platform(),
        "executable": sys.executable,
    }


def _json_default(obj: object) -> object:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _make_encoder(
    image_format: ImageFormat, jpeg_quality: int, png_compression: int, png_fast: bool
) -> Encoder:
    if image_format == "png":
        ext, params = ".png", [cv2.IMWRITE_PNG_COMPRESSION, png_compression]
        if png_compression == 0:
            # stored, not deflated: filtering would only cost time
            params += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
        elif png_fast:
            # sensor noise leaves LZ77 nothing to match; the entropy coding of the filtered
            # residuals is what compresses a camera frame, so skip the match search
            params += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]
            params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
    else:
        ext, params = ".jpg", [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]

    def encode(image: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(ext, image, params)
        if not ok:
            raise ValueError(f"cv2.imencode({ext}) failed for an image of shape {image.shape}")
        return buf.tobytes()

    return encode


class RecordingWriter:
    """Writes a recording folder; ``write_frame`` never blocks.

    Parameters
    ----------
    folder
        Created if missing; must not already hold a recording.
    image_format
        ``"png"`` (lossless) or ``"jpg"``.
    jpeg_quality, png_compression
        Encoder settings (0–100, 0–9). png_compression 0 stores the pixels undeflated
        (fastest, largest).
    png_fast
        For png_compression > 0: SUB filter and Huffman-only deflate instead of zlib's full
        search — still lossless png, on noisy 1280×720 frames about 2× faster to encode and
        smaller (benchmarks/bench_recording.py); the level then matters little.
    max_queue
        Frames waiting for the writer thread; beyond this, frames are dropped.
    encode
        ``image -> bytes`` replacing the cv2 encoder (tests inject a slow one).
    copy_images
        Copy each image when queued, so that the caller may draw on it afterwards.
    """

    def __init__(
        self,
        folder: str | Path,
        image_format: ImageFormat = "png",
        jpeg_quality: int = 95,
        png_compression: int = 1,
        max_queue: int = 64,
        *,
        png_fast: bool = True,
        encode: Encoder | None = None,
        copy_images: bool = True,
        block_when_full: bool = False,
    ) -> None:
        if image_format not in ("png", "jpg"):
            raise RecordingError(f"image format must be png or jpg, got {image_format!r}")
        if not 0 <= jpeg_quality <= 100 or not 0 <= png_compression <= 9:
            raise RecordingError("jpeg_quality must be 0–100 and png_compression 0–9")
        if max_queue < 1:
            raise RecordingError(f"max_queue must be at least 1, got {max_queue}")
        self.folder = Path(folder)
        if (self.folder / MARKER_FILE).exists() or (self.folder / FRAMES_CSV).exists():
            raise RecordingError(f"{self.folder} already holds a recording; pick a new folder")
        try:
            (self.folder / FRAMES_DIR).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordingError(f"cannot create recording folder {self.folder}: {exc}") from None
        self.image_format = image_format
        self.copy_images = copy_images
        self.block_when_full = block_when_full
        self._encode = encode or _make_encoder(
            image_format, jpeg_quality, png_compression, png_fast
        )
        self._settings = {
            "image_format": image_format,
            "jpeg_quality": jpeg_quality,
            "png_compression": png_compression,
            "png_fast": png_fast,
        }
        self._write_marker(closed=False)
        self.write_json("versions", versions())
        self._csv_fh = open(self.folder / FRAMES_CSV, "w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._csv_fh, lineterminator="\n")
        self._csv.writerow(FRAME_FIELDS)
        self._csv_fh.flush()

        self.dropped_frames = 0
        self.frames_written = 0
        self.failed_frames = 0
        self.error: str | None = None
        self._sequence = 0
        self._closed = False
        # unbounded: only images are limited (a dropped image still queues its small row)
        self._queue: queue.Queue[tuple[int | None, Frame, float, Pose | None] | None]
        self._queue = queue.Queue()
        self._max_queue = max_queue
        self._images_queued = 0
        self._count_lock = threading.Lock()
        self._room = threading.Event()  # set by the writer each time an image leaves
        self._thread = threading.Thread(target=self._writer, name="recording-writer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ loop side

    def write_frame(self, frame: Frame, t_processed_s: float, pose: Pose | None = None) -> bool:
        """Queue ``frame`` (processed at ``t_processed_s``, where the loop measured ``pose``)
        for writing; False if its image was dropped (queue full or closed) — its row, with
        the pose, is written all the same."""
        if self._closed:
            self.dropped_frames += 1
            return False
        if self.block_when_full:
            self._wait_for_room()
        elif self._images_queued >= self._max_queue:  # decide before paying for the copy
            self.dropped_frames += 1
            self._queue.put((None, frame, t_processed_s, pose))  # the row alone
            return False
        image = frame.image.copy() if self.copy_images else frame.image
        copy = Frame(image=image, t_s=frame.t_s, index=frame.index)
        with self._count_lock:
            self._images_queued += 1
        self._queue.put((self._sequence, copy, t_processed_s, pose))
        self._sequence += 1
        return True

    def _wait_for_room(self) -> None:
        """Wait while the image queue is full and the writer thread lives (a dead writer,
        whose error is in ``error``, never hangs the caller)."""
        while self._images_queued >= self._max_queue and self._thread.is_alive():
            self._room.wait(_WAIT_POLL_S)
            self._room.clear()

    @property
    def queued_frames(self) -> int:
        """Images waiting for the writer thread (approximate, for monitoring)."""
        return self._images_queued

    def stats(self) -> RecordingStats:
        return RecordingStats(
            self.frames_written, self.dropped_frames, self.failed_frames, self.error
        )

    # ------------------------------------------------------------------ side files

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` (dataclasses, numpy values and paths allowed) to ``name``.json,
        atomically."""
        path = self.folder / (name if name.endswith(".json") else f"{name}.json")
        text = json.dumps(obj, indent=2, sort_keys=True, default=_json_default, allow_nan=True)
        _atomic_write_bytes(path, (text + "\n").encode("utf-8"))
        return path

    def copy_file(self, src: str | Path, name: str | None = None) -> Path:
        """Copy ``src`` (e.g. the calibration file) into the recording, atomically."""
        src = Path(src)
        dst = self.folder / (name or src.name)
        tmp = dst.with_name(f".{dst.name}.tmp")
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
        return dst

    @property
    def log_path(self) -> Path:
        """Where the loop's RunLogWriter should write, so the reader finds the log."""
        return self.folder / LOG_FILE

    # ------------------------------------------------------------------ writer thread

    def _writer(self) -> None:
        frames_dir = self.folder / FRAMES_DIR
        while True:
            item = self._queue.get()
            if item is None:
                return
            seq, frame, t_processed_s, pose = item
            # repr of a float: every digit; float() first, or a numpy scalar writes itself
            # as "np.float64(…)" (numpy 2), which no reader takes for a number
            xyh = ["", "", ""] if pose is None else [repr(float(v)) for v in pose_fields(pose)]
            row = [frame.index, repr(float(frame.t_s)), repr(float(t_processed_s))]
            try:
                if seq is None:  # a dropped image: its row keeps the pose the loop used
                    self._csv.writerow([*row, "", *xyh])
                    self._csv_fh.flush()
                    continue
                name = f"{FRAMES_DIR}/{seq:06d}.{self.image_format}"
                try:
                    data = self._encode(frame.image)
                    _atomic_write_bytes(frames_dir / f"{seq:06d}.{self.image_format}", data)
                finally:
                    with self._count_lock:
                        self._images_queued -= 1
                    self._room.set()
                self._csv.writerow([*row, name, *xyh])
                self._csv_fh.flush()
            except (OSError, ValueError, cv2.error) as exc:
                # a full disk must not stop the robot: count, remember, keep going (the row
                # without its image, if the disk takes that much)
                self.failed_frames += 1
                if self.error is None:
                    self.error = f"recording frame {seq} failed: {exc}"
                with contextlib.suppress(OSError, ValueError):
                    self._csv.writerow([*row, "", *xyh])
                    self._csv_fh.flush()
                continue
            self.frames_written += 1

    def _write_marker(self, closed: bool) -> None:
        marker: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "closed": closed,
            **self._settings,
        }
        if closed:
            marker.update(dataclasses.asdict(self.stats()))
        self.write_json(MARKER_FILE, marker)

    def close(self) -> RecordingStats:
        """Write every queued frame, fsync, and mark the recording closed. Idempotent."""
        if self._closed:
            return self.stats()
        self._closed = True
        self._queue.put(None)  # blocks only while the queue is full; draining is the point
        self._thread.join()
        self._csv_fh.flush()
        os.fsync(self._csv_fh.fileno())
        self._csv_fh.close()
        self._write_marker(closed=True)
        return self.stats()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def pose_fields(pose: Pose) -> tuple[float, float, float]:
    return pose.x_m, pose.y_m, pose.heading_rad


@dataclass(frozen=True)
class FrameRow:
    """One frames.csv row: a frame the loop processed. ``file`` is empty when its image was
    dropped; ``pose`` is what the loop measured on it (None: no marker, or a version-1
    recording, which did not keep it)."""

    index: int
    t_capture_s: float
    t_processed_s: float
    file: str
    pose: Pose | None


class RecordedFrames:
    """FrameSource over a recording's frames, in order.

    The writer renames each image into place before listing it, so a listed frame that is
    missing or undecodable is damage, not a kill: the last listed frame is forgiven (the
    sequence ends before it, as with a torn frames.csv row), any earlier one raises.
    """

    def __init__(self, folder: Path, rows: list[tuple[int, float, float, str]]) -> None:
        self._folder = folder
        self._rows = list(rows)
        self._next = 0
        self.stopped_early: str | None = None  # why the sequence ended before frames.csv did
        self.last_file: Path | None = None  # the file of the frame read last

    def read(self, timeout_s: float | None = None) -> Frame | None:
        """The next recorded frame, or None at the end (``timeout_s`` is ignored).

        Raises
        ------
        RecordingError
            A frame file that is not a regular file (a FIFO would block the decoder), or a
            missing or undecodable frame with more frames listed after it.
        """
        del timeout_s
        if self._next >= len(self._rows) or self.stopped_early is not None:
            return None
        index, t_capture_s, _, file = self._rows[self._next]
        self._next += 1
        path = self._folder / file
        if path.exists() and not path.is_file():
            raise RecordingError(f"{path}: not a regular file (frames.csv names it as a frame)")
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.exists() else None
        if image is None:
            why = "missing" if not path.exists() else "not a decodable image"
            if self._next < len(self._rows):
                raise RecordingError(
                    f"{path}: {why} (frames.csv lists {len(self._rows) - self._next} "
                    "frame(s) after it)"
                )
            self.stopped_early = f"{file} is {why}"
            return None
        self.last_file = path
        return Frame(image=image, t_s=t_capture_s, index=index)

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    def close(self) -> None:
        self._next = len(self._rows)


def check_image(image: np.ndarray, path: Path | str) -> None:
    """Refuse what vision cannot take: anything but 8-bit grey or 3-channel BGR (a
    recording itself may hold any depth cv2 writes)."""
    channels = 1 if image.ndim == 2 else image.shape[2] if image.ndim == 3 else 0
    if image.dtype != np.uint8 or channels not in (1, 3):
        raise RecordingError(
            f"{path}: a {image.dtype} image with {channels} channel(s); "
            "frames must be 8-bit grey or BGR"
        )


def check_image_size(image: np.ndarray, size: tuple[int, int], path: Path | str) -> None:
    """Refuse a frame of another size than the calibration: the camera model would map its
    pixels to the wrong floor points."""
    h, w = image.shape[:2]
    if (w, h) != tuple(size):
        raise RecordingError(
            f"{path}: the frame is {w}x{h} but the calibration is for {size[0]}x{size[1]} "
            "(image_width/image_height)"
        )


# recording.json: the keys this reader relies on and their types
_MARKER_TYPES: dict[str, type | tuple[type, ...]] = {
    "format": str,
    "version": int,
    "closed": bool,
    "image_format": str,
}


def _regular_file(path: Path) -> bool:
    """True for a regular file, False if absent; a FIFO, folder or device is an error
    (opening a FIFO would block until someone writes to it)."""
    if not path.exists():
        return False
    if not path.is_file():
        raise RecordingError(f"{path}: not a regular file")
    return True


class RecordingReader:
    """Reads a recording folder written by RecordingWriter, complete or cut short.

    Raises
    ------
    RecordingError
        ``folder`` is not a recording, or one of its files is damaged; the message names
        the file and the field.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise RecordingError(f"{self.folder} is not a recording: no such folder")
        csv_path = self.folder / FRAMES_CSV
        has_csv = _regular_file(csv_path)
        has_marker = _regular_file(self.folder / MARKER_FILE)
        if not has_csv and not has_marker:
            raise RecordingError(f"{self.folder} is not a recording: no {FRAMES_CSV}")
        # a marker without frames.csv: killed right after creation, an empty recording
        self.rows = _read_frame_rows(csv_path) if has_csv else []  # every processed frame
        # the frames on disk, as RecordedFrames reads them
        self._rows = [
            (r.index, r.t_capture_s, r.t_processed_s, r.file) for r in self.rows if r.file
        ]
        marker = self.read_json(MARKER_FILE)
        self.marker: dict[str, Any] = {} if marker is None else _check_marker(marker, self.folder)
        _regular_file(self.log_path)  # a FIFO log.csv would hang the replay later

    @property
    def complete(self) -> bool:
        """True if the writer was closed; False if the process died mid-run."""
        return bool(self.marker.get("closed", False))

    def __len__(self) -> int:
        """Frames that reached the disk."""
        return len(self._rows)

    def dropped(self) -> list[FrameRow]:
        """Frames the loop processed whose image was not recorded, with the pose it used."""
        return [r for r in self.rows if not r.file]

    def frames(self) -> RecordedFrames:
        """A fresh FrameSource over the recorded frames."""
        return RecordedFrames(self.folder, self._rows)

    def frame_times(self) -> FrameTimes:
        return FrameTimes(
            index=np.array([r[0] for r in self._rows], dtype=np.int64),
            t_capture_s=np.array([r[1] for r in self._rows], dtype=float),
            t_processed_s=np.array([r[2] for r in self._rows], dtype=float),
        )

    @property
    def log_path(self) -> Path:
        return self.folder / LOG_FILE

    @property
    def has_log(self) -> bool:
        return self.log_path.is_file()

    def read_json(self, name: str) -> Any | None:
        """The content of ``name``.json, or None if it is absent.

        Raises
        ------
        RecordingError
            The file is there but is not readable JSON (a damaged file is not silently
            replaced by defaults).
        """
        path = self.folder / (name if name.endswith(".json") else f"{name}.json")
        if not _regular_file(path):
            return None
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise RecordingError(f"{path}: not UTF-8 (byte {exc.start})") from None
        except RecursionError:
            raise RecordingError(f"{path}: not valid JSON (nested too deeply)") from None
        except ValueError as exc:
            raise RecordingError(f"{path}: not valid JSON ({exc})") from None
        except OSError as exc:
            raise RecordingError(f"{path}: cannot read: {exc.strerror}") from None

    def config(self) -> Any | None:
        """The effective config the app stored as config.json, if any."""
        return self.read_json("config")

    def versions(self) -> dict[str, str] | None:
        return self.read_json("versions")


def _check_marker(marker: Any, folder: Path) -> dict[str, Any]:
    path = folder / MARKER_FILE
    if not isinstance(marker, dict):
        raise RecordingError(f"{path}: expected a JSON object, got {type(marker).__name__}")
    for key, kind in _MARKER_TYPES.items():
        if key in marker and not isinstance(marker[key], kind):
            raise RecordingError(
                f"{path}: {key}: expected {kind.__name__}, got {short_repr(marker[key])}"
            )
    if marker.get("format") != FORMAT_NAME:
        raise RecordingError(
            f"{path}: format: expected {FORMAT_NAME!r}, got {short_repr(marker.get('format'))}"
        )
    if marker.get("version") not in READABLE_VERSIONS:
        raise RecordingError(
            f"{path}: version: this program reads versions {READABLE_VERSIONS}, "
            f"got {short_repr(marker.get('version'))}"
        )
    if marker.get("image_format", "png") not in ("png", "jpg"):
        raise RecordingError(f"{path}: image_format: expected 'png' or 'jpg'")
    return marker


MAX_FRAME_INDEX = 2**53  # camera frame counters; beyond it an int64 column or a float breaks


def _frame_row(line: list[str], fields: tuple[str, ...]) -> FrameRow:
    """One frames.csv row; ValueError naming the field when it is damaged."""
    if len(line) != len(fields):
        raise ValueError(f"{len(line)} fields instead of {len(fields)}")
    index, t_capture, t_processed, file = line[:4]
    try:
        nums = (int(index), float(t_capture), float(t_processed))
    except ValueError:
        raise ValueError("index, t_capture_s or t_processed_s is not a number") from None
    if not 0 <= nums[0] <= MAX_FRAME_INDEX:
        raise ValueError(f"index must be in [0, {MAX_FRAME_INDEX}], got {short_repr(index)}")
    if not (math.isfinite(nums[1]) and math.isfinite(nums[2])):
        raise ValueError("t_capture_s and t_processed_s must be finite")
    f = Path(file)
    dropped = not file and len(fields) > 4  # version 2 keeps a dropped image's row
    if not dropped and (not file or f.is_absolute() or ".." in f.parts or "\x00" in file):
        raise ValueError(f"file: {short_repr(file)} is not a path inside the recording")
    pose = None
    if len(fields) > 4 and any(line[4:]):
        try:
            x, y, h = (float(v) for v in line[4:])
        except ValueError:
            raise ValueError("x_m, y_m or heading_rad is not a number") from None
        if not all(math.isfinite(v) for v in (x, y, h)):
            raise ValueError("x_m, y_m and heading_rad must be finite")
        pose = Pose(x, y, h)
    return FrameRow(nums[0], nums[1], nums[2], file, pose)


def _read_frame_rows(path: Path) -> list[FrameRow]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror}") from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the writer died mid-row: drop the torn row
    try:
        lines = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise RecordingError(f"{path}: not CSV ({exc})") from None
    fields = tuple(lines[0]) if lines else ()
    if fields not in (FRAME_FIELDS, FRAME_FIELDS_V1):
        raise RecordingError(
            f"{path} is not a recording's frame list "
            f"(bad header; expected {','.join(FRAME_FIELDS)})"
        )
    rows: list[FrameRow] = []
    for n, line in enumerate(lines[1:], start=2):
        try:
            rows.append(_frame_row(line, fields))
        except ValueError as exc:
            if n == len(lines):
                break  # a bad last row: the writer was killed writing it; drop it
            # a bad row with good rows after it is damage, not a kill: say where
            raise RecordingError(f"{path}: line {n}: {exc}") from None
    # frames are written in the order they were taken: rows out of order (an edit, a
    # merge of two recordings) replayed two frames and stopped as a camera stall, exit 0
    for n, (a, b) in enumerate(itertools.pairwise(rows), start=3):
        if b.index <= a.index or b.t_capture_s < a.t_capture_s:
            raise RecordingError(
                f"{path}: line {n}: frame {b.index} at t_capture_s {b.t_capture_s:.6g} "
                f"comes after frame {a.index} at {a.t_capture_s:.6g}: the rows are out of order"
            )
    return rows
