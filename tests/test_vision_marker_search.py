"""How the marker is searched for must not change what is measured.

The detector looks at half resolution first and then in a full-resolution window, converts
only the window it searches to grey, and refines the corners on a grey crop; each shortcut
must give the detection a whole-frame, full-resolution search gives.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.drivers.sim.synthetic_camera import SyntheticScene
from wmrtrack.drivers.sim.synthetic_setups import LEVELS, SETUPS, make_camera, poses_over_view
from wmrtrack.vision.marker import FLAG_DUPLICATE_ID, MarkerDetector, roi_around


def _frames(setup: str, level: str, n: int):
    camera = make_camera(setup)
    scene = SyntheticScene(camera, None, marker=MarkerSpec(), degradation=LEVELS[level], seed=2)
    for i, pose in enumerate(poses_over_view(camera, n, seed=3)):
        image, truth = scene.render(pose, t_s=i / 30.0)
        if truth.marker_visible:
            yield camera, image, truth


@pytest.mark.parametrize("setup", list(SETUPS))
@pytest.mark.parametrize("level", ["clean", "medium"])
def test_window_and_grey_input_measure_what_the_whole_frame_does(setup, level):
    n = 0
    for camera, image, truth in _frames(setup, level, 6):
        detector = MarkerDetector(camera)
        whole = detector.detect(image, 0.0)
        assert whole is not None and not whole.used_roi
        tracked = detector.detect(image, 0.0, roi=roi_around(whole, camera.image_size))
        grey = detector.detect(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), 0.0)
        assert tracked is not None and tracked.used_roi
        np.testing.assert_allclose(tracked.corners_px, whole.corners_px, atol=1e-9)
        assert grey is not None
        np.testing.assert_allclose(grey.corners_px, whole.corners_px, atol=1e-9)
        assert np.abs(whole.corners_px - truth.marker_corners_px).max() < 1.0
        n += 1
    assert n >= 4


@pytest.mark.parametrize("setup", ["1.5m-down", "3m-30deg"])
def test_two_markers_with_our_id_are_both_found_and_flagged(setup):
    # the half-resolution search returns after its first hits: it must look at all of them
    for camera, image, truth in _frames(setup, "clean", 6):
        c = truth.marker_corners_px
        size = int(np.ptp(c, axis=0).max()) + 30
        x0, y0 = (int(v) for v in c.min(axis=0) - 15)
        if min(x0, y0) < 0 or x0 + size > camera.width or y0 + size > camera.height:
            continue
        patch = image[y0 : y0 + size, x0 : x0 + size].copy()
        # paste a copy where it does not overlap the original, well inside the frame
        tx = 40 if x0 > camera.width / 2 else camera.width - 40 - size
        twice = image.copy()
        twice[100 : 100 + size, tx : tx + size] = patch
        if abs(tx - x0) < size and abs(100 - y0) < size:
            continue
        det = MarkerDetector(camera).detect(twice, 0.0)
        assert det is not None and FLAG_DUPLICATE_ID in det.flags
        return
    pytest.fail("no frame to paste a second marker into")
