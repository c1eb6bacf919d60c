"""`wmrtrack calibrate check`: flags a bumped camera, passes an untouched one."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from camera_moves import moved

from wmrtrack.app.cli import main
from wmrtrack.calibration.boards import CharucoSpec, detect_board
from wmrtrack.calibration.calib_file import Calibration, save_calibration
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.check import check_floor_board
from wmrtrack.calibration.floor import floor_extrinsics
from wmrtrack.drivers.sim.synthetic_boards import BoardPose
from wmrtrack.drivers.sim.synthetic_camera import Degradation, SyntheticScene

FLOOR = CharucoSpec(8, 6, 0.15, 0.11, "DICT_4X4_50")
FLOOR_ARGS = ["--board", "charuco", "--squares-x", "8", "--squares-y", "6"]
FLOOR_ARGS += ["--square", "0.15", "--marker", "0.11", "--dict", "DICT_4X4_50"]
TOLERANCE_MM = 2.0


def _camera() -> CameraModel:
    return CameraModel.looking_at(
        (0.0, -0.6, 2.2),
        tilt_rad=math.radians(15),
        focal_px=900,
        dist_coeffs=(-0.3, 0.1, 0.001, -0.001, 0.0),
    )


def _board_pose(cam: CameraModel) -> BoardPose:
    x0, y0, x1, y1 = FLOOR.extent_m()
    hit = cam.intersect_plane(np.array([[cam.cx, cam.cy]]))[0]
    return BoardPose.on_floor(hit[0] - 0.5 * (x0 + x1), hit[1] + 0.5 * (y0 + y1))


_RENDERS: dict[bytes, np.ndarray] = {}


def _image(cam: CameraModel, seed: int) -> np.ndarray:
    """The board where it lay at calibration, seen by ``cam`` (rendered once, blurred as the
    "mild" level), with an independent draw of the sensor noise (2 grey levels)."""
    key = cam.rvec.tobytes() + cam.tvec.tobytes()
    if key not in _RENDERS:
        scene = SyntheticScene(cam, None, degradation=Degradation(blur_px=0.6), seed=0)
        _RENDERS[key] = scene.render_board(FLOOR, _board_pose(_camera()))[0].astype(np.float64)
    noise = np.random.default_rng(seed).normal(0.0, 2.0, _RENDERS[key].shape)
    return np.clip(_RENDERS[key] + noise, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def calibrated() -> CameraModel:
    cam = _camera()
    det = detect_board(_image(cam, seed=100), FLOOR)
    return floor_extrinsics(cam.with_extrinsics(np.zeros(3), np.zeros(3)), det).camera


def test_unmoved_camera_passes_20_noise_draws(calibrated):
    cam = _camera()
    results = [
        check_floor_board(calibrated, detect_board(_image(cam, seed), FLOOR), TOLERANCE_MM)
        for seed in range(20)
    ]
    worst = max(r.floor_rms_mm for r in results)
    print(
        f"\n[check unmoved] worst floor RMS {worst:.2f} mm, "
        f"worst reprojection {max(r.reprojection_rms_px for r in results):.3f} px"
    )
    assert not any(r.moved for r in results)


BUMPS = {
    "shift x 5 mm": {"shift_m": (0.005, 0.0, 0.0)},
    "shift y 5 mm": {"shift_m": (0.0, 0.005, 0.0)},
    "shift -x -y 5 mm": {"shift_m": (-0.0035, -0.0035, 0.0)},
    "tilt 0.2 deg about image x": {"turn_rad": (math.radians(0.2), 0.0, 0.0)},
    "tilt 0.2 deg about image y": {"turn_rad": (0.0, math.radians(0.2), 0.0)},
}


@pytest.mark.parametrize("bump", list(BUMPS))
def test_moved_camera_is_flagged(calibrated, bump):
    bumped = moved(_camera(), **BUMPS[bump])
    r = check_floor_board(calibrated, detect_board(_image(bumped, 1), FLOOR), TOLERANCE_MM)
    print(f"\n[check {bump}] floor RMS {r.floor_rms_mm:.2f} mm, {r.reprojection_rms_px:.3f} px")
    assert r.moved


def test_check_command_exit_codes(calibrated, tmp_path, capsys):
    cam = _camera()
    calib = tmp_path / "camera.yaml"
    save_calibration(calib, Calibration.of_camera(calibrated))
    still, bumped = tmp_path / "still.png", tmp_path / "bumped.png"
    cv2.imwrite(str(still), _image(cam, 3))
    cv2.imwrite(str(bumped), _image(moved(cam, turn_rad=(math.radians(0.2), 0, 0)), 3))
    argv = ["calibrate", "check", "--calib", str(calib), *FLOOR_ARGS]
    assert main([*argv, str(still)]) == 0
    assert "calibration holds" in capsys.readouterr().out
    assert main([*argv, str(bumped)]) == 1
    assert "has moved" in capsys.readouterr().out
    # bad input: one line, exit 2
    assert main([*argv, str(tmp_path / "nope.png")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nope.png" in err
