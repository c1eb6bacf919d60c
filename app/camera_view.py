"""The camera image in the rerun recording, with what the loop made of it drawn over it:
the detected path, the marker, the reference point R and the tracking point P. One piece
for every mode, so sim and live recordings look the same."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from wmrtrack.app import viz
from wmrtrack.app.config import Config
from wmrtrack.app.perception import FrameResult
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.control.laws import tracking_point
from wmrtrack.control.types import ReferenceState
from wmrtrack.drivers.interfaces import Frame


def _on_floor(xy_m: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.zeros(len(xy))])


class CameraView:
    """Logs every n-th frame (config ``viewer.image_every_n_frames``) with its overlays.

    ``reference(t_s)`` gives R at a frame's time: the loop's own reference, so that R is
    drawn where the controller had it.
    """

    def __init__(
        self,
        rec,
        camera: CameraModel,
        cfg: Config,
        line_xy_m: np.ndarray,
        reference: Callable[[float], ReferenceState],
    ) -> None:
        self.rec, self.camera, self.cfg, self.reference = rec, camera, cfg, reference
        self.every = max(1, cfg.viewer.image_every_n_frames)
        viz.log_image_path(rec, camera.project(_on_floor(line_xy_m)), cfg.viewer.image_scale)
        viz.log_path(rec, line_xy_m, "floor/detected_path")

    def __call__(self, frame: Frame, result: FrameResult) -> None:
        if frame.index % self.every:
            return
        ref = self.reference(frame.t_s)
        points = [[ref.x_m, ref.y_m]]
        det = result.detection
        if det is not None:
            points.append(tracking_point(det.pose, self.cfg.robot.point_offset_m))
        px = self.camera.project(_on_floor(np.array(points)))
        v = self.cfg.viewer
        viz.log_camera_frame(
            self.rec,
            frame.t_s,
            frame.index,
            frame.image,
            scale=v.image_scale,
            jpeg_quality=v.jpeg_quality,
            marker_px=None if det is None else det.corners_px,
            r_px=px[0],
            p_px=px[1] if det is not None else None,
        )
