"""A video file as a FrameSource: every frame in order, on the file's own time axis.

Unlike :class:`~wmrtrack.drivers.camera.LiveCamera` nothing is dropped and nothing reads a
clock: frame i carries ``t_s = t0_s + i / fps`` (the container's rate unless one is given),
so replaying the same file gives the same frames with the same times, run after run.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from wmrtrack.drivers.camera import CameraError
from wmrtrack.drivers.interfaces import Frame


class VideoFileSource:
    """Frames of a video file, decoded one by one.

    Parameters
    ----------
    path
        The video file.
    fps
        Frame rate [1/s] for the time axis; None: the container's rate.
    t0_s
        Time of frame 0 [s].

    Raises
    ------
    CameraError
        The file is missing, cannot be decoded, has no frame, or has no frame rate and none
        was given.
    """

    def __init__(self, path: str | Path, fps: float | None = None, t0_s: float = 0.0) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise CameraError(f"video file {self.path}: no such file")
        cap = cv2.VideoCapture(str(self.path), cv2.CAP_ANY)
        if not cap.isOpened():
            raise CameraError(f"video file {self.path}: not a video OpenCV can decode")
        container_fps = cap.get(cv2.CAP_PROP_FPS)
        if fps is None:
            if not (math.isfinite(container_fps) and container_fps > 0):
                cap.release()
                raise CameraError(f"video file {self.path}: no frame rate in the file; pass fps")
            fps = container_fps
        elif not (math.isfinite(fps) and fps > 0):
            cap.release()
            raise CameraError(f"video file {self.path}: fps must be positive, got {fps}")
        ok, first = cap.read()
        if not ok or first is None:
            cap.release()
            raise CameraError(f"video file {self.path}: no decodable frame")
        self.fps = float(fps)
        self.size_px = (first.shape[1], first.shape[0])  # (width, height)
        self.t0_s = t0_s
        self._cap: cv2.VideoCapture | None = cap
        self._pending: np.ndarray | None = first
        self._next_index = 0
        # the container's count is an estimate for some formats; informational only
        self.frame_count_hint = max(0, round(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        self.ended = False  # read to its end (not closed before)

    def cut_short(self) -> str:
        """Why the file looks cut short, or "": read to its end with clearly fewer frames
        than its header counts (a copy or a recording interrupted mid-way; the header's
        count is an estimate for some formats, hence the margin)."""
        hint, got = self.frame_count_hint, self._next_index
        if not self.ended or hint <= 0 or got >= hint - max(1, round(0.02 * hint)):
            return ""
        return f"{self.path} ended after {got} frames, its header counts {hint}: cut short?"

    def read(self, timeout_s: float | None = None) -> Frame | None:
        """The next frame, or None at the end of the file (``timeout_s`` is ignored)."""
        del timeout_s  # accepted so live and file sources are interchangeable
        if self._cap is None:
            return None
        if self._pending is not None:
            image, self._pending = self._pending, None
        else:
            ok, image = self._cap.read()
            if not ok or image is None:
                self.close()
                self.ended = True
                return None
        i = self._next_index
        self._next_index += 1
        return Frame(image=image, t_s=self.t0_s + i / self.fps, index=i)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> VideoFileSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
