"""What vision hands the controller: a detection whose corners do not make the marker's
square is logged but never steers.

The data are a real case, from a live run recorded as JPEG (`run --camera synthetic
--record … --set record.image_format=jpg`): on frame 132 the compression moved the
marker's edges enough that the edge refinement failed, and ArUco's own corners made a
quadrilateral 8.7 mm off square on the floor, its heading 3° from the truth. Steering on it
put 5 mm into e2 for one frame (and made that recording's `replay --check` fail). The crop
round the marker is stored losslessly and put back where it was in the 1280×720 frame.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.config import load_config
from wmrtrack.app.perception import Perception
from wmrtrack.calibration.calib_file import load_calibration
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.vision.marker import FLAG_HIGH_RESIDUAL

DATA = Path(__file__).parent / "data" / "marker_high_residual"
CROP_AT = (581, 431)  # where the crop sat in the frame (x, y)
TRUE_HEADING_RAD = 0.0082  # the run's own pose of that frame, from the uncompressed image


def _frame_from_crop(name: str) -> Frame:
    camera = load_calibration(DATA / "calibration.yaml").camera_model()
    w, h = camera.image_size
    crop = cv2.imread(str(DATA / name))
    image = np.full((h, w, 3), 128, np.uint8)
    x, y = CROP_AT
    image[y : y + crop.shape[0], x : x + crop.shape[1]] = crop
    return Frame(image=image, t_s=1.0, index=0)


def _perception() -> Perception:
    camera = load_calibration(DATA / "calibration.yaml").camera_model()
    return Perception(camera, load_config(None, []))


def test_a_detection_off_square_is_logged_but_does_not_steer() -> None:
    result = _perception().locate(_frame_from_crop("frame132_x581_y431.png"))
    assert result.detection is not None, "the marker is still found (and logged)"
    assert FLAG_HIGH_RESIDUAL in result.detection.flags
    assert result.detection.quality.residual_m > 0.003
    # why it must not steer: its heading is degrees off
    assert abs(result.detection.pose.heading_rad - TRUE_HEADING_RAD) > np.radians(2.0)
    assert result.measurement is None


def test_the_frame_before_it_steers() -> None:
    """The control case: the previous frame of the same recording, same compression."""
    result = _perception().locate(_frame_from_crop("frame131_x581_y431.png"))
    assert result.measurement is not None
    assert result.detection.quality.residual_m < 0.001
    assert abs(result.measurement.pose.heading_rad - TRUE_HEADING_RAD) < np.radians(0.5)
