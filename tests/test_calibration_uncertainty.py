"""The calibration's reported uncertainty is honest, follows the views' coverage, is kept in
the file, and reaches detect's JSON.

Two kinds of views: corner-level noise (the board corners projected through the true camera
plus Gaussian noise, which is what the propagation assumes), and rendered views with the
boards detected in them as `calibrate` does, at 640x360 to keep the suite fast. Rendered
calibrations each have board poses of their own (independent_poses): the detector's error
is mostly a bias fixed by the pose, so calibrations sharing their poses share their errors.
benchmarks/bench_calibration.py runs the same at 1280x720 and more calibrations.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.calibration.boards import CharucoSpec, ChessboardSpec
from wmrtrack.calibration.calib_file import Calibration, load_calibration, save_calibration
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.uncertainty import point_covariances
from wmrtrack.drivers.sim.synthetic_boards import BoardPose, calibration_poses, pose_in_view
from wmrtrack.drivers.sim.synthetic_calibration import (
    NoisyRenders,
    calibrate_draw,
    floor_board_pose,
    independent_poses,
    truth_in_board_frame,
)

CHESS = ChessboardSpec(7, 5, 0.04)
FLOOR = CharucoSpec(8, 6, 0.15, 0.11, "DICT_4X4_50")
CHI2_2_90, CHI2_2_99 = 4.61, 9.21  # χ² quantiles, 2 degrees of freedom


def _camera(scale: float = 1.0) -> CameraModel:
    """1280x720 at scale 1, the same view and lens at any other scale."""
    return CameraModel.looking_at(
        (0.0, -0.6, 2.2),
        tilt_rad=math.radians(15),
        focal_px=900 * scale,
        image_size=(round(1280 * scale), round(720 * scale)),
        dist_coeffs=(-0.3, 0.1, 0.001, -0.001, 0.0),
    )


def _corner_poses(
    cam: CameraModel,
    rng: np.random.Generator,
    at: tuple[tuple[float, float], ...] = ((0.12, 0.15), (0.88, 0.15), (0.12, 0.85), (0.88, 0.85)),
) -> list[BoardPose]:
    """Boards pushed into the four image corners (centres at fractions ``at``), tilted."""
    w, h = cam.image_size
    x0, _, x1, _ = CHESS.extent_m()
    dist = cam.fx * (x1 - x0) / (0.3 * w)
    out = []
    for u, v in at:
        tx, ty = rng.uniform(-0.5, 0.5, 2)
        out.append(pose_in_view(cam, CHESS, (u * w, v * h), dist, tx, ty))
    return out


def _errors(draw, truth: CameraModel, px: np.ndarray, height_m: float):
    """Position error (N,2) [m] of the calibrated camera at ``px`` and its covariances."""
    e = (draw.camera.intersect_plane(px, height_m) - truth.intersect_plane(px, height_m))[:, :2]
    return e, point_covariances(draw.camera, draw.floor.covariance, px, height_m)


def test_reported_covariance_is_honest():
    cam = _camera()
    floor_pose = floor_board_pose(cam, FLOOR)
    truth = truth_in_board_frame(cam, floor_pose)
    poses = calibration_poses(cam, CHESS, 12, seed=1, fill=0.45)
    rng = np.random.default_rng(7)
    w, h = cam.image_size
    m2, err2, trace = [], [], []
    for _ in range(30):
        draw = calibrate_draw(cam, CHESS, poses, FLOOR, floor_pose, rng, noise_px=0.2)
        px = np.column_stack([rng.uniform(20, w - 20, 10), rng.uniform(20, h - 20, 10)])
        for height in (0.0, 0.15):
            e, c = _errors(draw, truth, px, height)
            m2 += list(np.einsum("ki,kij,kj->k", e, np.linalg.inv(c), e))
            err2 += list(np.sum(e * e, axis=1))
            trace += list(np.trace(c, axis1=1, axis2=2))
    m2 = np.array(m2)
    rms_err, rms_sigma = math.sqrt(np.mean(err2)), math.sqrt(np.mean(trace))
    print(
        f"\n[honesty] {len(m2)} poses: P(m²≤4.61) {np.mean(m2 <= CHI2_2_90):.3f}, "
        f"P(m²≤9.21) {np.mean(m2 <= CHI2_2_99):.3f}; RMS error {rms_err * 1e3:.2f} mm, "
        f"RMS √trace {rms_sigma * 1e3:.2f} mm"
    )
    assert np.mean(m2 <= CHI2_2_90) >= 0.90
    assert np.mean(m2 <= CHI2_2_99) >= 0.99
    assert rms_sigma <= 3.0 * rms_err


def test_corner_views_lower_sigma_and_error_in_the_corners():
    cam = _camera()
    floor_pose = floor_board_pose(cam, FLOOR)
    truth = truth_in_board_frame(cam, floor_pose)
    centre_poses = calibration_poses(cam, CHESS, 9, seed=1, fill=0.3)  # leaves corners empty
    w, h = cam.image_size
    corners_px = np.array([[80, 60], [w - 80, 60], [80, h - 60], [w - 80, h - 60]], float)
    sigma, err = {}, {}
    for name in ("centre only", "with corners"):
        rng = np.random.default_rng(3)
        s, e2 = [], []
        for _ in range(6):
            poses = centre_poses + (_corner_poses(cam, rng) if name == "with corners" else [])
            draw = calibrate_draw(cam, CHESS, poses, FLOOR, floor_pose, rng, noise_px=0.2)
            e, c = _errors(draw, truth, corners_px, 0.0)
            s += list(np.trace(c, axis1=1, axis2=2))
            e2 += list(np.sum(e * e, axis=1))
        sigma[name], err[name] = 1e3 * math.sqrt(np.mean(s)), 1e3 * math.sqrt(np.mean(e2))
    print(f"\n[coverage] image-corner 1-σ {sigma} mm, RMS error {err} mm")
    assert sigma["centre only"] > 2.0 * sigma["with corners"]
    assert err["centre only"] > err["with corners"]


def _small_camera() -> CameraModel:
    """The test camera at half its resolution: rendering and detection cost a quarter."""
    return _camera(0.5)


def _honesty(draws, truth_of, px_of, heights=(0.0, 0.15)):
    """m² of the position errors, their squared norms and the covariances' traces."""
    m2, err2, trace = [], [], []
    for draw, truth in zip(draws, truth_of, strict=True):
        px = px_of()
        for height in heights:
            e, c = _errors(draw, truth, px, height)
            m2 += list(np.einsum("ki,kij,kj->k", e, np.linalg.inv(c), e))
            err2 += list(np.sum(e * e, axis=1))
            trace += list(np.trace(c, axis1=1, axis2=2))
    return np.array(m2), np.array(err2), np.array(trace)


@pytest.fixture(scope="module")
def rendered_calibrations():
    """30 calibrations from rendered and detected views, each with board poses of its own:
    (camera, draws, the true camera of each in its floor frame)."""
    cam = _small_camera()
    renders = NoisyRenders(cam, cache=False)
    rng = np.random.default_rng(21)
    draws, truths = [], []
    while len(draws) < 30:
        poses, floor_pose = independent_poses(cam, CHESS, 8, FLOOR, rng)
        # a draw whose views the detector misses is drawn again (calibrate refuses it too)
        try:
            draws.append(calibrate_draw(cam, CHESS, poses, FLOOR, floor_pose, rng, renders=renders))
        except (CalibrationError, RuntimeError):
            continue
        truths.append(truth_in_board_frame(cam, floor_pose))
    return cam, draws, truths


def test_rendered_calibrations_err_as_their_covariance_says(rendered_calibrations):
    """The parameters' errors against their covariance: the mean m² of the intrinsics θ
    (χ²(9): mean 9, its standard error over 30 calibrations 0.8) and of the floor pose given
    θ (χ²(6): mean 6, 0.6). With findChessboardCornersSB's own sub-pixel corners θ's was 21.8
    (its bias moved cx by −0.5 px in every calibration); with cornerSubPix's, 8.4."""
    cam, draws, truths = rendered_calibrations
    m2_theta, m2_floor = [], []
    for draw, truth in zip(draws, truths, strict=True):
        est = draw.camera
        p = 4 + est.dist_coeffs.size
        d_theta = np.concatenate(
            [
                [est.fx - cam.fx, est.fy - cam.fy, est.cx - cam.cx, est.cy - cam.cy],
                est.dist_coeffs - np.resize(cam.dist_coeffs, p - 4),
            ]
        )
        omega = cv2.Rodrigues(est.rotation @ truth.rotation.T)[0].reshape(3)
        d_pose = np.concatenate([omega, est.tvec - truth.tvec])
        cov = draw.floor.covariance
        gain = cov[p:, :p] @ np.linalg.inv(cov[:p, :p])  # E[δpose | δθ] = gain δθ
        given = cov[p:, p:] - gain @ cov[:p, p:]
        rest = d_pose - gain @ d_theta
        m2_theta.append(d_theta @ np.linalg.solve(cov[:p, :p], d_theta))
        m2_floor.append(rest @ np.linalg.solve(given, rest))
    print(
        f"\n[honesty, rendered, parameters] mean m²: intrinsics {np.mean(m2_theta):.2f} (9), "
        f"floor pose given them {np.mean(m2_floor):.2f} (6)"
    )
    assert np.mean(m2_theta) <= 9 + 3 * math.sqrt(2 * 9 / 30)
    assert np.mean(m2_floor) <= 6 + 3 * math.sqrt(2 * 6 / 30)


def test_reported_covariance_is_honest_on_rendered_views(rendered_calibrations):
    """Issue 14's target on rendered sets. Measured 0.903 / 0.993 of 600 poses (mean m² 1.96):
    it holds, but at 30 calibrations the fraction's own sampling error is about ±0.03 (the
    poses of one calibration share its errors), so a covariance that is exactly right passes
    this about as often as not; the parameter-level test above is the sharper check."""
    cam, draws, truths = rendered_calibrations
    rng = np.random.default_rng(22)
    w, h = cam.image_size

    def px_of():
        return np.column_stack([rng.uniform(10, w - 10, 10), rng.uniform(10, h - 10, 10)])

    m2, err2, trace = _honesty(draws, truths, px_of)
    rms_err, rms_sigma = math.sqrt(np.mean(err2)), math.sqrt(np.mean(trace))
    print(
        f"\n[honesty, rendered] {len(draws)} calibrations, {len(m2)} poses: "
        f"P(m²≤4.61) {np.mean(m2 <= CHI2_2_90):.3f}, P(m²≤9.21) {np.mean(m2 <= CHI2_2_99):.3f}, "
        f"mean m² {np.mean(m2):.2f} (2); RMS error {rms_err * 1e3:.2f} mm, "
        f"RMS √trace {rms_sigma * 1e3:.2f} mm"
    )
    assert rms_sigma <= 3.0 * rms_err
    assert np.mean(m2 <= CHI2_2_90) >= 0.90
    assert np.mean(m2 <= CHI2_2_99) >= 0.99


def test_corner_views_lower_sigma_and_error_on_rendered_views():
    cam = _small_camera()
    renders = NoisyRenders(cam, cache=False)
    rng = np.random.default_rng(4)
    w, h = cam.image_size
    corners_px = np.array([[40, 30], [w - 40, 30], [40, h - 30], [w - 40, h - 30]], float)
    sigma, err = {"centre only": [], "with corners": []}, {"centre only": [], "with corners": []}
    done = 0
    while done < 5:
        centre = calibration_poses(cam, CHESS, 8, seed=int(rng.integers(2**31)), fill=0.3)
        corner = _corner_poses(cam, rng, ((0.2, 0.24), (0.8, 0.24), (0.2, 0.76), (0.8, 0.76)))
        _, floor_pose = independent_poses(cam, CHESS, 0, FLOOR, rng)
        truth = truth_in_board_frame(cam, floor_pose)
        # the same noise draw for both calibrations: the corner views are all that differs
        state = rng.bit_generator.state
        try:
            rows = {}
            for name, poses in (("centre only", centre), ("with corners", centre + corner)):
                rng.bit_generator.state = state
                draw = calibrate_draw(cam, CHESS, poses, FLOOR, floor_pose, rng, renders=renders)
                e, c = _errors(draw, truth, corners_px, 0.0)
                rows[name] = (np.trace(c, axis1=1, axis2=2), np.sum(e * e, axis=1))
        except (CalibrationError, RuntimeError):
            continue
        for name, (s, e2) in rows.items():
            sigma[name] += list(s)
            err[name] += list(e2)
        done += 1
    sig = {k: 1e3 * math.sqrt(np.mean(v)) for k, v in sigma.items()}
    rms = {k: 1e3 * math.sqrt(np.mean(v)) for k, v in err.items()}
    print(f"\n[coverage, rendered] image-corner RMS 1-σ {sig} mm, RMS error {rms} mm")
    assert sig["centre only"] > 2.0 * sig["with corners"]
    assert rms["centre only"] > rms["with corners"]


def test_file_keeps_the_uncertainty_and_old_files_load(tmp_path):
    cov = np.diag(np.arange(1.0, 10.0)) * 1e-3
    calib = Calibration(
        np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]]),
        np.zeros(5),
        (1280, 720),
        rvec=np.array([3.0, 0.0, 0.0]),
        tvec=np.array([0.0, 0.0, 2.0]),
        std_deviations_intrinsics=np.sqrt(np.diag(cov)),
        intrinsics_covariance=cov,
        calibration_covariance=np.eye(15) * 1e-6,
        calibration_corners_px=np.array([[1.0, 2.0], [3.0, 4.0]]),
    )
    save_calibration(tmp_path / "c.yaml", calib)
    back = load_calibration(tmp_path / "c.yaml")
    assert np.allclose(back.intrinsics_covariance, cov)
    assert np.allclose(back.covariance, np.eye(15) * 1e-6)
    assert back.std_deviations_intrinsics.shape == (9,)
    old = Calibration(calib.camera_matrix, calib.dist_coeffs, (1280, 720))
    save_calibration(tmp_path / "old.yaml", old)
    assert load_calibration(tmp_path / "old.yaml").covariance is None


def test_a_covariance_of_the_wrong_size_is_refused(tmp_path, capsys):
    calib = Calibration(
        np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]]),
        np.zeros(5),
        (1280, 720),
        intrinsics_covariance=np.eye(4),
    )
    save_calibration(tmp_path / "c.yaml", calib)
    image = tmp_path / "x.png"
    import cv2

    cv2.imwrite(str(image), np.zeros((720, 1280, 3), np.uint8))
    assert main(["detect", "--calib", str(tmp_path / "c.yaml"), str(image)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "intrinsics_covariance" in err


@pytest.mark.parametrize("with_covariance", [True, False])
def test_detect_reports_the_pose_sigma(tmp_path, capsys, with_covariance):
    import cv2

    from wmrtrack.calibration.marker_spec import MarkerSpec
    from wmrtrack.control.types import Pose
    from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene

    cam = _camera()
    scene = SyntheticScene(cam, None, marker=MarkerSpec(), seed=1)
    hit = cam.intersect_plane(np.array([[150.0, 120.0]]), 0.15)[0]
    image, _ = scene.render(Pose(hit[0], hit[1], 0.3))
    cv2.imwrite(str(tmp_path / "robot.png"), image)
    cov = np.diag([1.0, 1.0, 0.5, 0.5, 1e-6, 1e-6, 1e-8, 1e-8, 1e-7, 1e-8, 1e-8, 1e-8, 0, 0, 0])
    cov = cov + np.diag([0] * 12 + [1e-6] * 3)
    calib = Calibration.of_camera(cam, calibration_covariance=cov if with_covariance else None)
    save_calibration(tmp_path / "c.yaml", calib)
    argv = ["detect", "--calib", str(tmp_path / "c.yaml"), "--no-path", str(tmp_path / "robot.png")]
    assert main(argv) == 0
    robot = json.loads(capsys.readouterr().out)["robot"]
    print(robot["position_sigma_mm"], robot["heading_sigma_deg"])
    assert robot["position_sigma_mm"] > 0 and robot["heading_sigma_deg"] > 0
    if with_covariance:
        assert robot["position_sigma_mm"] > 1.0  # 1 mm of camera shift alone gives ~1.5 mm
    else:
        assert robot["position_sigma_mm"] < 1.0  # the corners' noise only


def test_grid_coverage_names_the_empty_cells_and_the_views_to_add():
    from wmrtrack.calibration.intrinsics import grid_coverage_of

    w, h = 1280, 720
    centre = np.array([[u, v] for u in np.linspace(330, 950, 8) for v in np.linspace(190, 530, 6)])
    grid = grid_coverage_of([centre], (w, h))
    assert len(grid.empty_cells) == 12  # the ring of border cells
    text = grid.describe()
    assert "top left" in text and "bottom right" in text and "edges" in text
    everywhere = np.array(
        [[u, v] for u in np.linspace(5, w - 5, 8) for v in np.linspace(5, h - 5, 8)]
    )
    assert grid_coverage_of([everywhere], (w, h)).describe() == ""


def test_three_floor_placements_pin_the_camera_better_than_one():
    from wmrtrack.calibration.floor import floor_extrinsics, refine_floor_jointly
    from wmrtrack.drivers.sim.synthetic_calibration import corner_view

    cam = _camera()
    first = floor_board_pose(cam, FLOOR)
    truth = truth_in_board_frame(cam, first)
    x, y = first.translation_m[:2]
    others = [BoardPose.on_floor(x - 1.0, y + 0.3, 0.4), BoardPose.on_floor(x + 1.0, y - 0.2, -0.3)]
    intrinsics = cam.with_extrinsics(np.zeros(3), np.zeros(3))
    rng = np.random.default_rng(2)
    one, three = [], []
    for _ in range(10):
        dets = [corner_view(cam, FLOOR, p, 0.3, rng) for p in (first, *others)]
        single = floor_extrinsics(intrinsics, dets[0]).camera.camera_centre_m
        joint, _ = refine_floor_jointly(intrinsics, dets)
        one.append(np.linalg.norm(single - truth.camera_centre_m))
        three.append(np.linalg.norm(joint.camera.camera_centre_m - truth.camera_centre_m))
    rms1, rms3 = (
        1e3 * math.sqrt(np.mean(np.square(one))),
        1e3 * math.sqrt(np.mean(np.square(three))),
    )
    print(
        f"\n[floor placements] camera-centre error RMS: 1 placement {rms1:.2f} mm, 3: {rms3:.2f} mm"
    )
    assert rms3 < 0.8 * rms1
