"""The simulated run on simulated time: plant + motor link + (optionally) camera, scheduled
at their own rates around one TrackingLoop. Deterministic for a given seed."""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wmrtrack.app.config import Config, assumed_latency_s, with_assumed_latency
from wmrtrack.app.loop import PoseMeasurement, TickRecord, TrackingLoop
from wmrtrack.app.sim.scenario import Scenario
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.excitation import Excitation
from wmrtrack.control.model import RobotParams
from wmrtrack.control.path import ReferencePath
from wmrtrack.control.reference import time_to_stop
from wmrtrack.control.types import Pose
from wmrtrack.drivers.link_host import HostConfig
from wmrtrack.drivers.sim.direct_sim_link import DirectSimLink
from wmrtrack.drivers.sim.emulated_board import BoardConfig
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.sim.sim_link import ProtocolSimLink

SimLink = DirectSimLink | ProtocolSimLink

# The paper's idealised setting (`sim --continuous`): both laws and the pose at 1 kHz, a
# camera without latency or jitter, ideal wheel speeds (no encoder counting, no observer).
CONTINUOUS = (
    "rates.camera_hz=1000.0",
    "rates.telemetry_hz=1000.0",
    "rates.plant_hz=1000.0",
    "sim.camera_latency_s=0.0",
    "sim.frame_jitter_s=0.0",
    "sim.encoder_counts_per_rev=0",
    "estimator.wheel_speed_cutoff_hz=0.0",
)

EPS = 1e-9


@dataclass(frozen=True)
class SimResult:
    records: list[TickRecord]
    stop_reason: str
    sim_time_s: float
    # each frame's way on simulated time (vision takes none): see summary.latency_summary
    latency_s: dict[str, list[float]] = field(default_factory=dict)


@dataclass(frozen=True)
class PlantTruth:
    """`sim --plant FILE`: the simulated robot's true values, apart from the controller's
    model (its ``[robot]``) and the camera's true latency (``sim.camera_latency_s``)."""

    robot: RobotParams
    camera_latency_s: float
    # where the marker really sits on the robot (the renderer draws it there; vision
    # assumes the controller's marker.offset_m / yaw_rad); None: where the config says
    marker: MarkerSpec | None = None


def plant_config(cfg: Config, truth: PlantTruth | None = None) -> PlantConfig:
    """The simulated robot: the configured model, scaled by the configured mismatch, with
    the configured odometry errors; or, with a plant file, the robot it describes."""
    s = cfg.sim
    return PlantConfig(
        params=truth.robot if truth else cfg.robot.scaled(s.mass_factor, s.inertia_factor),
        viscous_v_nspm=s.viscous_v_nspm,
        viscous_omega_nmsprad=s.viscous_omega_nmsprad,
        disturbance_force_n=s.disturbance_force_n,
        disturbance_moment_nm=s.disturbance_moment_nm,
        motor_torque_max_nm=s.motor_torque_max_nm,
        step_s=1.0 / cfg.rates.plant_hz,
        wheel_radius_error_right=s.wheel_radius_error_right,
        wheel_radius_error_left=s.wheel_radius_error_left,
        half_axle_error=s.half_axle_error,
        wheel_slip_noise=s.wheel_slip_noise,
        seed=s.seed,
    )


def board_config(cfg: Config) -> BoardConfig:
    """The emulated board of the simulated robot."""
    return BoardConfig(
        torque_limit_nm=cfg.sim.motor_torque_max_nm,
        telemetry_rate_hz=cfg.rates.telemetry_hz,
        encoder_counts_per_rev=cfg.sim.encoder_counts_per_rev,
    )


@dataclass(frozen=True)
class CameraTiming:
    """When the simulated camera's frames reach the loop, and what the loop believes.

    Frame k is exposed at k/camera_hz and arrives ``latency_s`` later, give or take a
    uniform ``jitter_s``; with probability ``drop`` it never arrives. The loop dates each
    frame as a live camera does: arrival minus the latency it *assumes*
    (``assumed_latency_s``), which is wrong exactly when the assumption is.
    """

    period_s: float
    latency_s: float
    jitter_s: float
    drop: float
    assumed_latency_s: float


def camera_timing(cfg: Config, truth: PlantTruth | None = None) -> CameraTiming:
    s = cfg.sim
    return CameraTiming(
        1.0 / cfg.rates.camera_hz,
        truth.camera_latency_s if truth else s.camera_latency_s,
        s.frame_jitter_s,
        s.frame_drop,
        assumed_latency_s(cfg, simulated=True),
    )


def default_link(cfg: Config, plant: RobotPlant) -> SimLink:
    """The configured simulated motor link: through the STM32 protocol, or straight."""
    s = cfg.sim
    if s.link == "direct":
        return DirectSimLink(
            plant,
            seed=s.seed,
            telemetry_noise_radps=s.telemetry_noise_radps,
            encoder_counts_per_rev=s.encoder_counts_per_rev,
        )
    return ProtocolSimLink(
        plant,
        board_config(cfg),
        telemetry_rate_hz=cfg.rates.telemetry_hz,
        seed=s.seed,
        telemetry_noise_radps=s.telemetry_noise_radps,
        host=HostConfig(stale_after_s=cfg.safety.telemetry_stale_s),
    )


# (plant, exposure time, the capture time the loop will believe) → the measured pose
MeasureFn = Callable[[RobotPlant, float, float], PoseMeasurement | None]


def noisy_truth(cfg: Config, rng: np.random.Generator) -> MeasureFn:
    """Camera 'none': the true pose plus Gaussian noise of the configured size."""

    def measure(plant: RobotPlant, t_s: float, t_believed_s: float) -> PoseMeasurement:
        p = plant.pose
        s = cfg.sim
        n = rng.normal(0.0, 1.0, 3)
        return PoseMeasurement(
            Pose(
                p.x_m + s.pose_noise_m * n[0],
                p.y_m + s.pose_noise_m * n[1],
                p.heading_rad + s.heading_noise_rad * n[2],
            ),
            t_believed_s,
        )

    return measure


def run_sim(
    cfg: Config,
    scenario: Scenario,
    duration_s: float | None = None,
    measure: MeasureFn | None = None,
    link_factory: Callable[[RobotPlant], SimLink] | None = None,
    sink: Callable[[TickRecord], None] | None = None,
    progress: Callable[[float, float], None] | None = None,
    path: ReferencePath | None = None,
    truth: PlantTruth | None = None,
    excitation: Excitation | None = None,
    controller_gains: Any = None,
) -> SimResult:
    """Run the scenario on simulated time.

    Events: a camera frame exposed every 1/camera_hz, reaching the loop after the simulated
    camera's latency (see CameraTiming), a telemetry sample every 1/telemetry_hz, the plant
    integrated in between. Ends when the loop stops (path end, a safety stop) or at
    ``duration_s``. ``path`` is what the controller follows (default: the scenario's true
    path; with a camera, the one vision detected).
    """
    cfg = with_assumed_latency(cfg, simulated=True)
    rng = np.random.default_rng(cfg.sim.seed)
    plant = RobotPlant(plant_config(cfg, truth), scenario.start_pose(cfg.robot.point_offset_m))
    link = link_factory(plant) if link_factory else default_link(cfg, plant)
    measure = measure or noisy_truth(cfg, rng)
    records: list[TickRecord] = []

    def keep(rec: TickRecord) -> None:
        records.append(rec)
        if sink is not None:
            sink(rec)

    loop = TrackingLoop(
        cfg,
        path or scenario.path,
        link,
        sink=keep,
        truth=lambda: plant.pose,
        excitation=excitation,
        controller_gains=controller_gains,
    )
    duration = scenario.duration_s if duration_s is None else duration_s
    if excitation is not None and duration_s is None:
        duration = excitation.seconds + 1.0  # the first pose arrives after the latency
    # for the progress display: the run usually ends when the robot has settled at the end
    expected = min(
        duration, time_to_stop(loop.path.length_m, cfg.reference) + cfg.safety.settle_at_end_s
    )
    timing = camera_timing(cfg, truth)
    frame_rng = np.random.default_rng([cfg.sim.seed, 1])  # apart from the pose noise's
    cam_dt, tel_dt = timing.period_s, 1.0 / cfg.rates.telemetry_hz
    pending: list[tuple[float, int, float, PoseMeasurement | None]] = []  # heap by arrival
    latency: dict[str, list[float]] = {"exposure_to_grab": [], "grab_to_pose": []}
    latency["pose_to_command"] = []
    latency["t_command_s"] = []  # when each pose_to_command ended: the chain's time axis
    waiting_since: float | None = None  # a pose that no torque was computed with yet
    n_cam = n_tel = 0
    t = 0.0
    loop.start(0.0)
    try:
        while t <= duration + EPS and loop.running:
            if t >= n_cam * cam_dt - EPS:
                jitter, dropped = frame_rng.uniform(-1.0, 1.0), frame_rng.random() < timing.drop
                if not dropped:
                    arrival = t + max(0.0, timing.latency_s + timing.jitter_s * jitter)
                    believed = arrival - timing.assumed_latency_s
                    meas = measure(plant, t, believed)
                    heapq.heappush(pending, (arrival, n_cam, t, meas))
                n_cam += 1
            while pending and pending[0][0] <= t + EPS:
                _, _, exposed, meas = heapq.heappop(pending)
                loop.on_frame(meas, t)
                if meas is not None:
                    latency["exposure_to_grab"].append(t - exposed)
                    latency["grab_to_pose"].append(0.0)
                    waiting_since = t
            if t >= n_tel * tel_dt - EPS:
                loop.on_telemetry(link.telemetry(), t)
                n_tel += 1
                if waiting_since is not None:
                    latency["pose_to_command"].append(t - waiting_since)
                    latency["t_command_s"].append(t)
                    waiting_since = None
            # advance to the next event (camera or telemetry), at most one plant step
            t_next = min(n_cam * cam_dt, n_tel * tel_dt, t + plant.config.step_s)
            if pending:
                t_next = min(t_next, pending[0][0])
            dt = max(t_next - t, EPS)
            link.advance(dt)
            t = plant.t_s
            if progress is not None and n_tel % 200 == 0:
                progress(t, expected)
    finally:
        if loop.running:
            loop.stop("duration")
        link.advance(tel_dt)  # let the stop reach the (emulated) board
    return SimResult(records, loop.stop_reason or "duration", t, latency)
