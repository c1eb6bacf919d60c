"""The camera image in the rerun recording, with what the loop made of it drawn over it:
the detected path, the marker, the reference point R and the tracking point P; on the
floor view, R, P and the robot at every frame; and vision's 1-σ of each pose beside the
errors (e1, e2 and e3 plots), on the ``frame`` timeline as well as on
``time``. One piece for every mode, so sim and live recordings look the same."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from wmrtrack.app import palette, viz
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
    """Logs every n-th frame (config ``viewer.image_every_n_frames``) with its overlays,
    and the floor's R, P and robot at every frame.

    ``reference(t_s)`` gives R at a frame's time: the loop's own reference, so that R is
    drawn where the controller had it. ``stream`` (the run's viz.SeriesStream) learns each
    frame's index, so that the ticks after it carry it on the ``frame`` timeline, and
    sends the floor's samples with its chunks.
    """

    def __init__(
        self,
        rec,
        camera: CameraModel,
        cfg: Config,
        line_xy_m: np.ndarray,
        reference: Callable[[float], ReferenceState],
        stream: viz.SeriesStream,
        others_xy_m: tuple[np.ndarray, ...] = (),
    ) -> None:
        self.rec, self.camera, self.cfg, self.reference = rec, camera, cfg, reference
        self.stream = stream
        self.every = max(1, cfg.viewer.image_every_n_frames)
        viz.log_image_path(rec, camera.project(_on_floor(line_xy_m)), cfg.viewer.image_scale)
        viz.log_path(rec, line_xy_m, "floor/detected_path", palette.PATH_DETECTED)
        viz.log_other_pieces(
            rec,
            others_xy_m,
            [camera.project(_on_floor(p)) for p in others_xy_m],
            cfg.viewer.image_scale,
        )

    def __call__(self, frame: Frame, result: FrameResult) -> None:
        self.stream.set_frame(frame.index)
        ref = self.reference(frame.t_s)
        det = result.detection
        unc = result.uncertainty
        sigma = None
        if det is not None and unc is not None:
            sigma = (unc.position_sigma_mm, unc.heading_sigma_deg)
        self.stream.add_floor(
            frame.t_s, frame.index, (ref.x_m, ref.y_m), None if det is None else det.pose, sigma
        )
        if frame.index % self.every:
            return
        points = [[ref.x_m, ref.y_m]]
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
