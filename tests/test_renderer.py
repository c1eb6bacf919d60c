"""The synthetic camera checked against the camera model, independently of the renderer's code.

Edges are measured by area: in a clean image a pixel's value is the coverage-weighted mix of
the two colours either side of an edge, so summing the coverage across an edge locates it
to a small fraction of a pixel without any detector in between.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from wmrtrack.calibration.camera import CameraModel
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.types import Pose, Twist
from wmrtrack.drivers.sim.render_raster import Rasteriser
from wmrtrack.drivers.sim.synthetic_boards import BLACK, WHITE
from wmrtrack.drivers.sim.synthetic_camera import (
    Degradation,
    SyntheticCamera,
    SyntheticScene,
    TapeSpec,
)

LENSES = {
    "none": (0.0, 0.0, 0.0, 0.0, 0.0),
    "mild": (-0.08, 0.02, 0.0005, -0.0003, 0.0),
    "strong": (-0.35, 0.15, 0.001, -0.001, -0.03),
}


def _camera(lens: str, tilt_deg: float = 20.0) -> CameraModel:
    return CameraModel.looking_at(
        (0.0, -0.8, 2.0),
        tilt_rad=math.radians(tilt_deg),
        focal_px=900,
        dist_coeffs=LENSES[lens],
    )


# ------------------------------------------------------------------ rasteriser
@pytest.mark.parametrize("supersample", [4, 8])
def test_polygon_coverage_is_unbiased(supersample):
    raster = Rasteriser(CameraModel.looking_at((0, 0, 2)), supersample=supersample)
    rng = np.random.default_rng(0)
    offsets, centroid_err = [], []
    ys, xs = np.mgrid[0:80, 0:80]
    for _ in range(100):
        centre = rng.uniform(30, 50, 2)
        side = rng.uniform(8, 20)
        a = rng.uniform(0, math.pi)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        square = (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2) @ rot.T + centre
        cov = raster.coverage([square], (80, 80)).astype(np.float64)
        area = cov.sum()
        offsets.append((math.sqrt(area) - side) / 2)  # how far each edge sits off
        centroid_err.append(
            np.hypot((cov * xs).sum() / area - centre[0], (cov * ys).sum() / area - centre[1])
        )
    assert abs(np.mean(offsets)) < 0.01
    assert np.max(np.abs(offsets)) < 0.5 / supersample
    assert np.max(centroid_err) < 0.7 / supersample


# ------------------------------------------------------------------ tape edge
@pytest.mark.parametrize("lens", sorted(LENSES))
@pytest.mark.parametrize("y_m", [-0.3, 0.4])
def test_straight_tape_edges_lie_where_the_model_says(lens, y_m):
    cam = _camera(lens)
    width = 0.025
    path = np.array([[-3.0, y_m], [3.0, y_m]])
    tape = TapeSpec(width_m=width, colour_bgr=(40, 40, 40))
    with_tape, _ = SyntheticScene(cam, path, tape=tape, floor_texture=False).render(None)
    floor, _ = SyntheticScene(cam, None, floor_texture=False).render(None)
    f = floor[..., 1].astype(np.float64)
    t = f * 40.0 / 186.0  # the tape takes the same lighting as the floor (green channel)
    cov = np.clip((f - with_tape[..., 1]) / (f - t), 0.0, 1.0)
    # model: the projected edges y = y_m ± w/2, sampled densely
    xs = np.linspace(-3.0, 3.0, 20001)
    edges = {
        side: cam.project(np.column_stack([xs, np.full_like(xs, y_m + side * width / 2), 0 * xs]))
        for side in (+1, -1)
    }
    errors = []
    for u in range(100, cam.width - 100, 37):
        top_model, bottom_model = sorted(
            float(np.interp(u, e[:, 0], e[:, 1])) for e in edges.values()
        )
        if not (5 < top_model and bottom_model < cam.height - 5):
            continue
        col = cov[:, u]
        mid = round((top_model + bottom_model) / 2)
        assert col[mid] > 0.99, "the tape centre pixel must be fully covered"
        lo, hi = int(top_model) - 3, int(bottom_model) + 4
        top = mid + 0.5 - col[lo : mid + 1].sum()
        bottom = mid + 0.5 + col[mid + 1 : hi].sum()
        errors += [top - top_model, bottom - bottom_model]
    assert len(errors) > 20
    assert np.max(np.abs(errors)) < 0.1, f"edge error up to {np.max(np.abs(errors)):.3f} px"


def _tape_coverage_measured(cam: CameraModel, path: np.ndarray, width: float) -> np.ndarray:
    tape = TapeSpec(width_m=width, colour_bgr=(40, 40, 40))
    with_tape, _ = SyntheticScene(cam, path, tape=tape, floor_texture=False).render(None)
    floor, _ = SyntheticScene(cam, None, floor_texture=False).render(None)
    f = floor[..., 1].astype(np.float64)
    return np.clip((f - with_tape[..., 1]) / (f - f * 40.0 / 186.0), 0.0, 1.0)


def _arc_tape_coverage_exact(cam, window, centre, radius, a0, a1, width, n_sub=8):
    """Coverage of the square-ended tape along an arc, by sampling each pixel n_sub² times."""
    x0, y0, x1, y1 = window
    sub = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    us = (np.arange(x0, x1)[:, None] + sub).ravel()
    vs = (np.arange(y0, y1)[:, None] + sub).ravel()
    uu, vv = np.meshgrid(us, vs)
    floor = cam.intersect_plane(np.column_stack([uu.ravel(), vv.ravel()]), 0.0)
    rel = floor[:, :2] - centre
    r = np.hypot(rel[:, 0], rel[:, 1])
    ang = np.mod(np.arctan2(rel[:, 1], rel[:, 0]) - a0, 2 * math.pi)  # from the start, CCW
    inside = (np.abs(r - radius) <= width / 2) & (ang <= a1 - a0)
    inside = inside.reshape(len(vs), len(us))
    blocks = inside.reshape(y1 - y0, n_sub, x1 - x0, n_sub)
    return blocks.mean(axis=(1, 3))


@pytest.mark.parametrize("lens", ["none", "strong"])
@pytest.mark.parametrize("spacing_m", [0.001, 0.02])
@pytest.mark.parametrize("clockwise", [False, True])
def test_tape_ends_square_where_the_path_ends(lens, spacing_m, clockwise):
    # a path that is one arc, so both ends are where the tape turns: the tape must stop square
    # at the centreline's ends (no round join, no seam overlap past them), measured by area
    cam = _camera(lens, tilt_deg=10.0)
    width, radius = 0.019, 0.3
    centre = np.array([0.0, -0.5])
    a0, a1 = -0.4 * math.pi, 0.9 * math.pi
    n = math.ceil(radius * (a1 - a0) / spacing_m) + 1
    ang = np.linspace(a0, a1, n)
    path = centre + radius * np.column_stack([np.cos(ang), np.sin(ang)])
    if clockwise:
        path = path[::-1]
    cov = _tape_coverage_measured(cam, path, width)
    for end in (path[0], path[-1]):
        u, v = cam.project(np.array([[*end, 0.0]]))[0]
        window = (round(u) - 25, round(v) - 25, round(u) + 26, round(v) + 26)
        exact = _arc_tape_coverage_exact(cam, window, centre, radius, a0, a1, width)
        x0, y0, x1, y1 = window
        got = cov[y0:y1, x0:x1]
        beyond = exact == 0.0
        # the old round join at the vertex 1 mm before an end put ~20 px² of tape past it;
        # what is left is anti-aliasing along the end line
        assert got[beyond].sum() < 0.3, f"tape past the end: {got[beyond].sum():.2f} px²"
        # the side edges sit ~0.02 px out on a densely sampled path (1.3 px² over ~50 px of
        # edge in the window, measured); a rounded or lengthened end adds far more
        assert abs(got.sum() - exact.sum()) < 2.0, (got.sum(), exact.sum())
        assert np.abs(got - exact).max() < 0.2


# ------------------------------------------------------------------ marker
def _marker_scene(lens: str, supersample: int = 4) -> SyntheticScene:
    return SyntheticScene(
        _camera(lens), None, marker=MarkerSpec(size_m=0.15), seed=2, supersample=supersample
    )


def _poses(n: int) -> list[Pose]:
    return [Pose(-0.8 + 0.07 * i, 0.1 + 0.03 * i, 0.37 * i) for i in range(n)]


def _render_as_copies(scene: SyntheticScene, pose: Pose, copies: int, detail: bool = True):
    """The robot drawn the way motion blur draws it, as ``copies`` sub-poses (here all the
    same pose): half the supersampling on interleaved grids, and (``detail``) the marker's
    box again at the full supersampling, as render does."""
    if copies == 1:
        return scene.render(pose)
    image = scene._background.copy()
    marker = scene._marker_polys if detail else None
    scene._draw_objects(image, [scene.robot_polygons(pose)] * copies, detail=marker)
    return image, scene.render(pose)[1]


@pytest.mark.parametrize("lens", sorted(LENSES))
@pytest.mark.parametrize("supersample", [4, 8])
@pytest.mark.parametrize("copies", [1, 4])
def test_marker_outer_edges_lie_where_the_model_says(lens, supersample, copies):
    """Still (one copy, full supersampling) and as motion blur draws it (four copies on
    interleaved half-resolution grids): the same edges, to the same accuracy."""
    errors = _marker_edge_errors(_marker_scene(lens, supersample), copies)
    assert len(errors) > 100
    assert abs(errors.mean()) < 0.03
    # coverage comes in steps of 1/supersample, so single rows can be off by up to about one
    # step on slanted edges (measured); the edge as a whole is not (mean above)
    assert np.percentile(np.abs(errors), 95) < 0.55 / supersample + 0.03
    assert np.abs(errors).max() < 1.0 / supersample + 0.03


@pytest.mark.parametrize("lens", ["none", "strong"])
def test_interleaved_half_grids_alone_are_unbiased(lens):
    """Without the marker's full-resolution pass, four copies on the interleaved half grids
    still put edges where the model says on average; single rows scatter as on a half grid
    (cv2.fillPoly is not exact point sampling), which is why the marker is drawn again."""
    errors = _marker_edge_errors(_marker_scene(lens, 4), 4, detail=False)
    assert len(errors) > 100
    assert abs(errors.mean()) < 0.03
    assert np.percentile(np.abs(errors), 95) < 0.55 / 2 + 0.03
    assert np.percentile(np.abs(errors), 95) > 0.55 / 4 + 0.03  # not the full grid's


def _marker_edge_errors(scene: SyntheticScene, copies: int, detail: bool = True) -> np.ndarray:
    """Measured minus model position [px] of the marker's outer edges, row by row."""
    cam = scene.camera
    errors = []
    for pose in _poses(12):
        image, truth = _render_as_copies(scene, pose, copies, detail)
        if not truth.marker_visible:
            continue
        g = image[..., 1].astype(np.float64)
        cov = np.clip((WHITE[1] - g) / (WHITE[1] - BLACK[1]), 0.0, 1.0)  # black fraction
        corners = truth.marker_corners_floor_m
        centre_px = truth.marker_corners_px.mean(axis=0)
        for i in range(4):
            a, b = corners[i], corners[(i + 1) % 4]
            s = np.linspace(0.3, 0.7, 200)[:, None]  # stay clear of the corners
            side_px = cam.project(a + s * (b - a))
            d = side_px[-1] - side_px[0]
            if abs(d[1]) < abs(d[0]):
                continue  # measure along rows only: sides steeper than 45°
            for v in range(int(side_px[:, 1].min()) + 1, int(side_px[:, 1].max())):
                u_model = float(np.interp(v, *(side_px[:, [1, 0]][np.argsort(side_px[:, 1])].T)))
                inward = 1 if centre_px[0] > u_model else -1
                # black border is one cell (~10 px) wide: sum coverage from white to deep black
                u0 = round(u_model)
                if inward > 0:
                    run = cov[v, u0 - 3 : u0 + 4]
                    edge = (u0 + 3.5) - run.sum()
                else:
                    run = cov[v, u0 - 3 : u0 + 4]
                    edge = (u0 - 3.5) + run.sum()
                errors.append(edge - u_model)
    return np.asarray(errors)


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_aruco_finds_the_marker_where_the_model_projects_it(lens):
    scene = _marker_scene(lens)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementMinAccuracy = 0.001
    params.cornerRefinementMaxIterations = 100
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params
    )
    dists = []
    for pose in _poses(16):
        image, truth = scene.render(pose)
        if not truth.marker_visible:
            continue
        corners, ids, _ = detector.detectMarkers(image)
        assert ids is not None and 0 in ids.ravel()
        found = corners[list(ids.ravel()).index(0)].reshape(4, 2)
        dists.append(np.linalg.norm(found - truth.marker_corners_px, axis=1))
    dists = np.concatenate(dists)
    # OpenCV's corner refinement pulls L-shaped corners ~0.15 px inward (the edge test above
    # shows the image itself is right to a few hundredths), hence the mean / max split
    assert dists.mean() < 0.3
    assert dists.max() < 0.6


# ------------------------------------------------------------------ scene behaviour
def test_robot_body_hides_the_tape_under_it():
    cam = _camera("none")
    path = np.array([[-2.0, 0.55], [2.0, 0.55]])
    scene = SyntheticScene(cam, path, floor_texture=False, marker=MarkerSpec(size_m=0.08))
    empty, _ = scene.render(None)
    image, _ = scene.render(Pose(0.0, 0.5, 0.0))
    # the ray to this tape point passes through the body's top face, clear of the marker
    u, v = (round(c) for c in cam.project(np.array([[0.09, 0.55, 0.0]]))[0])
    assert empty[v, u, 1] < 60, "tape there without the robot"
    assert np.abs(image[v, u].astype(int) - scene.body.top_bgr).max() <= 2


def test_sensor_noise_has_its_sigma_and_is_new_every_frame():
    """The noise bank's windows: each frame's noise has the configured σ (within 5 %, as
    drawn fresh), zero mean, and is uncorrelated with the next frame's at the same pixel."""
    cam = _camera("none")
    clean = SyntheticScene(cam, None, floor_texture=False).render(None)[0].astype(float)
    noisy = SyntheticScene(cam, None, degradation=Degradation(noise_sigma=3.0), floor_texture=False)
    a = noisy.render(None, 0.0)[0] - clean
    b = noisy.render(None, 1 / 30)[0] - clean
    assert abs(a.std() / 3.0 - 1.0) < 0.05 and abs(b.std() / 3.0 - 1.0) < 0.05
    assert abs(a.mean()) < 0.05
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.01


def test_degradations_are_seeded_and_local_motion_blur():
    cam = _camera("mild")
    deg = Degradation(noise_sigma=3.0, blur_px=0.8, gain=0.9, gradient=0.2, jpeg_quality=85)
    a, _ = SyntheticScene(cam, None, degradation=deg, seed=4).render(Pose(0, 0.5, 0), 1.0)
    b, _ = SyntheticScene(cam, None, degradation=deg, seed=4).render(Pose(0, 0.5, 0), 1.0)
    c, _ = SyntheticScene(cam, None, degradation=deg, seed=5).render(Pose(0, 0.5, 0), 1.0)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    blur = Degradation(motion_blur=True, exposure_s=0.03)
    scene = SyntheticScene(cam, None, degradation=blur, floor_texture=False)
    sharp, _ = scene.render(Pose(0, 0.5, 0))
    moving, _ = scene.render(Pose(0, 0.5, 0), twist=Twist(1.0, 0.0))
    diff = np.abs(sharp.astype(int) - moving).max(axis=2) > 3
    assert diff.any()
    rows, cols = np.nonzero(diff)
    # only the robot smears: the changed region is small
    assert (cols.max() - cols.min()) < 200 and (rows.max() - rows.min()) < 200


def test_synthetic_camera_is_a_frame_source():
    cam = _camera("none")
    scene = SyntheticScene(cam, None, floor_texture=False)
    source = SyntheticCamera(scene, lambda t: Pose(0.1 * t, 0.5, 0.0), fps=10.0, n_frames=3)
    frames = [source.read() for _ in range(4)]
    assert frames[3] is None
    assert [f.index for f in frames[:3]] == [0, 1, 2]
    assert [f.t_s for f in frames[:3]] == pytest.approx([0.0, 0.1, 0.2])
    assert frames[2].truth.pose.x_m == pytest.approx(0.02)
    assert frames[0].image.shape == (cam.height, cam.width, 3)
    source.close()
    assert SyntheticCamera(scene, lambda t: None).read().truth.pose is None


def test_motion_blur_sub_poses_follow_the_image_motion():
    """Sub-poses spaced ≤ 0.5 px in the image, in whole groups of four (the interleaved
    grids): none for a robot at rest, four at the paper's 0.1 m/s, the full 8 when it moves
    far; a 1 px smear drawn with 4 sub-poses looks like the same smear drawn with 8."""
    from wmrtrack.drivers.sim import synthetic_camera as sc

    cam = _camera("none")
    blur = Degradation(motion_blur=True, exposure_s=1 / 60)
    scene = SyntheticScene(cam, None, degradation=blur, floor_texture=False)
    pose = Pose(0, 0.5, 0)
    assert scene._subpose_count(pose, Twist(0.0, 0.0), 1 / 60) == 1
    assert scene._subpose_count(pose, Twist(0.1, 0.0), 1 / 60) == 4
    assert scene._subpose_count(pose, Twist(1.0, 0.5), 1 / 60) == 8
    few, _ = scene.render(pose, twist=Twist(0.1, 0.0))
    step = sc._SUBPOSE_STEP_PX
    try:
        sc._SUBPOSE_STEP_PX = 1e-9
        many, _ = scene.render(pose, twist=Twist(0.1, 0.0))
    finally:
        sc._SUBPOSE_STEP_PX = step
    diff = np.abs(few.astype(int) - many).max(axis=2)
    # the marker's box is drawn at the full supersampling (as a still robot): as close as
    # 3 and 7 sub-poses were before the half grids; the body's outline comes from the half
    # grids, whose coverage steps are twice as coarse
    corners = scene._truth(pose, 0.0).marker_corners_px
    (u0, v0), (u1, v1) = corners.min(axis=0) - 2, corners.max(axis=0) + 2
    inside = np.zeros(diff.shape, bool)
    inside[int(v0) : int(v1) + 1, int(u0) : int(u1) + 1] = True
    assert diff[inside].max() <= 16
    assert diff[~inside].max() <= 32
