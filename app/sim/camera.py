"""`wmrtrack sim --camera synthetic`: the renderer stands in for the camera, vision runs on
its frames, and every frame's ground truth scores what vision measured."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wmrtrack.app.config import Config
from wmrtrack.app.errors import UserError
from wmrtrack.app.loop import PoseMeasurement
from wmrtrack.app.perception import FrameResult, Perception
from wmrtrack.app.sim.scenario import Scenario
from wmrtrack.app.vision_log import VisionLog
from wmrtrack.calibration.camera import CameraModel
from wmrtrack.control.path import ReferencePath
from wmrtrack.drivers.interfaces import Frame
from wmrtrack.drivers.sim.plant import RobotPlant
from wmrtrack.drivers.sim.synthetic_camera import Degradation, SyntheticScene
from wmrtrack.drivers.sim.synthetic_camera import TapeSpec as RenderTape
from wmrtrack.vision.path_line import PathDetectionError, PathLine


def synthetic_camera_model(cfg: Config) -> CameraModel:
    s = cfg.synthetic
    return CameraModel.looking_at(
        s.position_m,
        tilt_rad=math.radians(s.tilt_deg),
        yaw_rad=math.radians(s.yaw_deg),
        focal_px=s.focal_px,
        image_size=(s.width, s.height),
        dist_coeffs=s.distortion,
    )


def synthetic_scene(cfg: Config, camera: CameraModel, path_xy_m: np.ndarray) -> SyntheticScene:
    s, m = cfg.synthetic, cfg.marker
    return SyntheticScene(
        camera,
        path_xy_m,
        marker=m,
        tape=RenderTape(width_m=cfg.tape.width_m),
        degradation=Degradation(
            noise_sigma=s.noise_sigma,
            blur_px=s.blur_px,
            motion_blur=s.motion_blur,
            exposure_s=0.5 / s.fps,
            jpeg_quality=s.jpeg_quality or None,
        ),
        seed=cfg.sim.seed,
    )


@dataclass(frozen=True)
class VisionStart:
    """What vision found in the first frame: the path the controller will follow."""

    line: PathLine
    path: ReferencePath
    path_error_mm: dict
    survey: np.ndarray  # the image the path was found in
    near_xy_m: tuple[float, float]  # where the robot stood: the path starts at this end


def detect_start(
    cfg: Config,
    scenario: Scenario,
    camera: CameraModel,
    scene: SyntheticScene,
    perception: Perception,
) -> VisionStart:
    """Find the robot in the first frame and the path in a survey frame without the robot.

    The robot stands on the start of the tape, hiding it: a path found with the robot in
    view would begin wherever its body ends. As on the real set-up, the path is surveyed
    from an image of the empty floor (DESIGN.md: "from a survey image taken without the
    robot"); the robot's position then says which end is the start.
    """
    start = scenario.start_pose(cfg.robot.point_offset_m)
    image, _ = scene.render(start, 0.0)
    first = perception.detector.detect(image, 0.0)
    if first is None:
        raise UserError("sim: the marker is not visible in the first frame (camera setup?)", 3)
    survey, _ = scene.render(None, 0.0)
    near = (first.pose.x_m, first.pose.y_m)
    try:
        line = perception.find_path(survey, near)
    except PathDetectionError as exc:
        raise UserError(f"sim: no usable path in the survey frame: {exc}", 3) from None
    d = scenario.path.distance_to(line.points_m[:, 0], line.points_m[:, 1]) * 1e3
    err = {
        "mean": round(float(d.mean()), 4),
        "max": round(float(d.max()), 4),
        "length_m": round(line.length_m, 4),
        "true_length_m": round(scenario.path.length_m, 4),
    }
    return VisionStart(line, perception.reference_path(line), err, survey, near)


def vision_measure(
    scene: SyntheticScene,
    perception: Perception,
    stats: VisionLog,
    on_frame: Callable[[Frame, FrameResult], None] | None = None,
) -> Callable[[RobotPlant, float], PoseMeasurement | None]:
    """run_sim's measure hook: render the plant's true pose, run vision, score it.

    ``on_frame`` gets each frame when it is exposed; its ``t_s`` is the capture time the loop
    will believe (arrival − assumed latency)."""
    index = [0]

    def measure(plant: RobotPlant, t_s: float, t_believed_s: float) -> PoseMeasurement | None:
        # drawn where the robot is at the exposure, dated as the loop will believe it was
        image, truth = scene.render(plant.pose, t_s, plant.twist)
        index[0] += 1
        frame = Frame(image, t_believed_s, index[0], truth)
        result = perception.locate(frame)
        stats.add(frame, result)
        if on_frame is not None:
            on_frame(frame, result)
        return result.measurement

    return measure
