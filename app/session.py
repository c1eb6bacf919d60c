"""What every recorded run stores besides frames and log: the effective config, the
calibration, the survey image the path was found in, and when and where it started."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.config import Config, config_as_dict
from wmrtrack.app.errors import UserError
from wmrtrack.app.recording import RecordingError, RecordingWriter
from wmrtrack.app.replay import RUN_FILE, SURVEY_IMAGE
from wmrtrack.calibration.calib_file import Calibration, save_calibration
from wmrtrack.calibration.camera import CameraModel

CALIBRATION_FILE = "calibration.yaml"


def check_record_folder(folder: Path) -> None:
    """``--record`` must name a missing or empty folder: a recording writes config.json,
    log.csv, calibration.yaml, … and would overwrite files of those names. Commands call
    this before any work, and open_recorder again."""
    folder = Path(folder)
    if folder.exists() or folder.is_symlink():
        if not folder.is_dir():
            raise UserError(f"--record {folder} exists and is not a folder")
        if any(folder.iterdir()):
            raise UserError(f"--record {folder} is not empty; record into a new or empty folder")


def open_recorder(folder: Path, cfg: Config, *, simulated_time: bool = False) -> RecordingWriter:
    """A new recording in ``folder`` (missing or empty, see check_record_folder). On
    simulated time it never drops a frame (the simulator waits for the disk), so a sim
    recording always passes its own ``replay --check``."""
    check_record_folder(folder)
    try:
        rec = RecordingWriter(
            folder,
            cfg.record.image_format,
            jpeg_quality=cfg.record.jpeg_quality,
            block_when_full=simulated_time,
        )
    except RecordingError as exc:
        raise UserError(str(exc)) from None
    rec.write_json("config", config_as_dict(cfg))
    return rec


def record_setup(
    rec: RecordingWriter,
    cfg: Config,
    camera: CameraModel,
    survey: np.ndarray,
    t_start_s: float,
    near_xy_m: tuple[float, float],
) -> None:
    save_calibration(
        rec.folder / CALIBRATION_FILE,
        Calibration.of_camera(camera, board="(the camera model the run used)"),
    )
    # the survey in the recording's own image format: lossless png, or a small jpg
    name = SURVEY_IMAGE if rec.image_format == "png" else SURVEY_IMAGE.replace(".png", ".jpg")
    params = [cv2.IMWRITE_JPEG_QUALITY, cfg.record.jpeg_quality] if name.endswith(".jpg") else []
    cv2.imwrite(str(rec.folder / name), survey, params)
    record_start(rec, t_start_s, near_xy_m)


def record_start(rec: RecordingWriter, t_start_s: float, near_xy_m: tuple[float, float]) -> None:
    """When the loop started (its reference point R starts moving then) and where the robot
    stood. Replay starts its loop at exactly this time: a start off by 10 ms puts R 1 mm
    elsewhere, which ``replay --check`` sees."""
    rec.write_json(RUN_FILE, {"t_start_s": t_start_s, "start_near_xy_m": list(near_xy_m)})
