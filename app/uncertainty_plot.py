"""The picture `calibrate intrinsics` / `calibrate floor` write: the camera image with contour
lines of the 1-σ position uncertainty [mm] and the corners the calibration saw."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import replaced_file
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.uncertainty import sigma_map

# contour levels [mm]: 1-2-5 steps
_LEVELS_MM = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
_LINE_BGR = (0, 160, 255)
_CORNER_BGR = (0, 200, 0)


def uncertainty_image(
    background: np.ndarray,
    camera: CameraModel,
    covariance: np.ndarray,
    corners_px: np.ndarray | None,
    height_m: float | None,
    title: str,
) -> np.ndarray:
    """BGR image: contours of √trace of the position covariance [mm] (``height_m`` None:
    of a ray at 1 m), green dots at the corners seen."""
    out = (
        background.copy() if background.ndim == 3 else cv2.cvtColor(background, cv2.COLOR_GRAY2BGR)
    )
    out = (0.6 * out).astype(np.uint8)
    _, _, sigma = sigma_map(camera, covariance, height_m, step_px=16)
    w, h = camera.image_size
    full = cv2.resize((sigma * 1e3).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    full = np.nan_to_num(full, nan=1e6)
    if corners_px is not None:
        for u, v in np.round(np.asarray(corners_px).reshape(-1, 2)).astype(int):
            cv2.circle(out, (int(u), int(v)), 2, _CORNER_BGR, -1)
    for level in _LEVELS_MM:
        mask = (full >= level).astype(np.uint8)
        if not mask.any() or mask.all():
            continue
        contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, _LINE_BGR, 1, cv2.LINE_AA)
        for c in contours:
            if len(c) < 20:
                continue
            x, y = c[len(c) // 2][0]
            label = f"{level:g}"
            cv2.putText(
                out,
                label,
                (int(x) + 2, int(y) - 2),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
    cv2.putText(
        out, title, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA
    )
    return out


def write_uncertainty_png(path: Path, image: np.ndarray) -> None:
    try:
        with replaced_file(path) as tmp:
            if not cv2.imwrite(str(tmp), image):
                raise OSError("cannot encode the image")
    except (cv2.error, OSError):
        raise UserError(f"{path}: cannot write the uncertainty picture") from None
