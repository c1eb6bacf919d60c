"""The colours of a run's pictures, shared by the rerun viewer (app/viz.py) and the
matplotlib figures (app/plots.py), so that R, P, the paths and each series look the same in
both. Imports neither rerun nor matplotlib: colours are 8-bit sRGB triples here; ``mpl()``
turns one into matplotlib's 0–1 floats.

Which colour is what (the README's viewer section lists the same):

========================  ===========  ==============================================
name                      colour       drawn as
========================  ===========  ==============================================
``REFERENCE_R``           red          the reference point R (larger dot)
``TRACKING_P``            green        the tracking point P (smaller dot, drawn on top)
``ROBOT``                 dark blue    the robot's body outline and heading arrow
``TRACK``                 blue         the axle centre P_o's track
``PATH_REFERENCE``        dark grey    the path the run was scored against (in sim the
                                       taped path itself, live the surveyed path)
``PATH_DETECTED``         purple       the path vision found in the survey image
``PATH_OTHERS``           pink         tape vision saw but left out of the path (also
                                       on `detect --overlay`)
``MARKER``                yellow       the marker's outline in the camera image
``GRID``                  light grey   the floor view's 0.1 m grid
``COMMAND``               black        a command (v_p, ω_p): thin, over the measured value
``MEASURED``              blue         a measured value (v, ω): wide, under the command
``RIGHT`` / ``LEFT``      orange/cyan  right / left wheel
``POSE_SIGMA``            grey         vision's 1-σ of the pose (position in the e1, e2
                                       plot, heading in the e3 plot), dashed-thin
========================  ===========  ==============================================

The series colours follow matplotlib's default cycle ("tab10"), so a figure's curve has the
colour it would have had anyway, and the viewer's matches it.
"""

from __future__ import annotations

RGB = tuple[int, int, int]

# the tab10 cycle (matplotlib's default), by name
BLUE: RGB = (31, 119, 180)
ORANGE: RGB = (255, 127, 14)
GREEN: RGB = (44, 160, 44)
RED: RGB = (214, 39, 40)
PURPLE: RGB = (148, 103, 189)
PINK: RGB = (227, 119, 194)
GREY: RGB = (127, 127, 127)
CYAN: RGB = (23, 190, 207)

REFERENCE_R: RGB = RED
TRACKING_P: RGB = GREEN
ROBOT: RGB = (10, 50, 120)  # darker than its track, so the arrow shows on it
TRACK: RGB = BLUE
PATH_REFERENCE: RGB = (70, 70, 70)
PATH_DETECTED: RGB = PURPLE
PATH_OTHERS: RGB = PINK
MARKER: RGB = (255, 200, 0)
GRID: RGB = (215, 215, 215)
COMMAND: RGB = (20, 20, 20)
MEASURED: RGB = BLUE
RIGHT: RGB = ORANGE
LEFT: RGB = CYAN

# the tracking errors (Fig. 4) and the latency chain: one colour each, in cycle order
E1: RGB = BLUE
E2: RGB = ORANGE
E3: RGB = PURPLE
POSE_AGE: RGB = GREY
EXPOSURE_TO_GRAB: RGB = BLUE
GRAB_TO_POSE: RGB = ORANGE
POSE_TO_COMMAND: RGB = GREEN
LATENCY_TOTAL: RGB = RED
# vision's 1-σ of the pose (calibration and corner residual), beside the errors it bounds
POSE_SIGMA: RGB = GREY


def mpl(colour: RGB) -> tuple[float, float, float]:
    """``colour`` as matplotlib wants it (floats in [0, 1])."""
    return (colour[0] / 255.0, colour[1] / 255.0, colour[2] / 255.0)
