"""Path detection on real-looking floors (issue 12): every scene of
drivers/sim/floor_scenes.py, with the default config, scored against the renderer's truth.

- ``path``: mean distance of the seen detected points to the true centreline ≤ 1 mm, ≥ 95 %
  of the visible true centreline within 3 mm of the detection, no detected point farther
  than one tape width (19 mm) from every true tape;
- ``no_path``: PathDetectionError;
- ``ambiguous`` (a Y of equal tapes): PathDetectionError naming the place ("near …").

The robot is located first, as `wmrtrack detect` does: the marker's pose is where the path
starts; where the marker is hidden, the scene's start point (what a user would give).
benchmarks/real_floors.py prints the same figures as a table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from path_scoring import score

from wmrtrack.app.config import load_config
from wmrtrack.app.perception import Perception
from wmrtrack.app.sim.camera import synthetic_camera_model
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.control.types import wrap_angle
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.sim.floor_scenes import (
    SCENE_NAMES,
    SPECS,
    default_camera,
    floor_scene,
    paper_path,
)
from wmrtrack.vision.path_line import PathDetectionError

MEAN_MAX_M = 1e-3
WITHIN_3MM_MIN = 0.95
FALSE_MAX_M = 0.019  # one tape width


def _by(expectation: str) -> list[str]:
    return [n for n in SCENE_NAMES if SPECS[n].expectation == expectation]


def locate_and_find(name: str):
    """(scene, detection or None, near point, PathLine) — raises PathDetectionError."""
    scene = floor_scene(name)
    cfg = load_config(None, [])
    perception = Perception(scene.camera, cfg)
    det = perception.locate(Frame(scene.image, t_s=0.0, index=0)).detection
    near = (det.pose.x_m, det.pose.y_m) if det is not None else scene.start_xy_m
    line = perception.find_path(scene.image, near, robot_in_view=True)
    return scene, det, near, line


def test_scenes_use_the_default_camera_and_the_paper_path() -> None:
    cam, app_cam = default_camera(), synthetic_camera_model(load_config(None, []))
    assert cam.image_size == app_cam.image_size == (1280, 720)
    assert np.allclose(cam.camera_matrix, app_cam.camera_matrix)
    assert np.allclose(cam.dist_coeffs, app_cam.dist_coeffs)
    assert np.allclose(cam.rvec, app_cam.rvec) and np.allclose(cam.tvec, app_cam.tvec)
    assert np.allclose(paper_path().points_m, load_scenario("paper").path.points_m)


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_scene_truth_is_consistent(name: str) -> None:
    scene = floor_scene(name)
    assert scene.image.shape == (720, 1280, 3) and scene.image.dtype == np.uint8
    assert scene.expectation in ("path", "no_path", "ambiguous")
    assert (scene.path_m is not None) == (scene.expectation != "no_path")
    if scene.pose is not None:
        assert scene.hidden_px.any()
        # the start point a user would give is on the robot
        assert (
            math.hypot(scene.start_xy_m[0] - scene.pose.x_m, scene.start_xy_m[1] - scene.pose.y_m)
            < 0.01
        )


# Not yet met, written down rather than hidden (strict: a fix makes these fail loudly):
NOT_YET = {
    # the light patches inside the tape and its gaps next to the robot's body stop the
    # tape's extension into the body's exclusion early, and the 0.5 m bridge under the body
    # then misses the visible tape beside it: 89 % within 3 mm, mean 1.6 mm
    "worn_tape": "worn patches beside the robot: the bridge under the body misses 11 %",
    # white tape 30 grey levels above a speckled light floor (±10): "auto" finds it light
    # with a contrast of 0.06, at which the closing/opening floor estimate, sitting on the
    # speckle's envelope, lets half the floor through; setting [tape] by hand does not
    # help either (same background): the floor estimate must change first
    "white_tape": "white tape on speckled light floor: floor estimate biased by speckle",
}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(reason=NOT_YET[n], strict=True))
        if n in NOT_YET
        else n
        for n in _by("path")
    ],
)
def test_path_found_on_real_floor(name: str) -> None:
    scene, _det, _near, line = locate_and_find(name)
    s = score(line.points_m, scene)
    assert s.max_false_m <= FALSE_MAX_M, (
        f"a detected point {1e3 * s.max_false_m:.1f} mm off every tape"
    )
    assert s.mean_m <= MEAN_MAX_M, f"mean {1e3 * s.mean_m:.2f} mm"
    assert s.within_3mm >= WITHIN_3MM_MIN, f"{100 * s.within_3mm:.1f} % within 3 mm"


@pytest.mark.parametrize("name", _by("no_path"))
def test_no_path_where_there_is_none(name: str) -> None:
    with pytest.raises(PathDetectionError):
        locate_and_find(name)


@pytest.mark.parametrize("name", _by("ambiguous"))
def test_ambiguous_branch_is_an_error_naming_the_place(name: str) -> None:
    with pytest.raises(PathDetectionError, match="near"):
        locate_and_find(name)


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_marker_figures_on_real_floors(name: str) -> None:
    scene = floor_scene(name)
    if scene.pose is None:
        pytest.skip("no robot in this scene")
    det = (
        Perception(scene.camera, load_config(None, []))
        .locate(Frame(scene.image, t_s=0.0, index=0))
        .detection
    )
    if not scene.marker_detectable:
        assert det is None, "the marker is covered, yet detected"
        return
    assert det is not None
    pos = math.hypot(det.pose.x_m - scene.pose.x_m, det.pose.y_m - scene.pose.y_m)
    head = abs(math.degrees(wrap_angle(det.pose.heading_rad - scene.pose.heading_rad)))
    assert pos < 0.5e-3, f"position error {1e3 * pos:.3f} mm"
    assert head < 0.3, f"heading error {head:.3f} deg"
