"""Configuration: one TOML file loaded once into frozen dataclasses and passed in explicitly.

Unknown sections or keys are an error (a typo must not silently fall back to a default).
Every numeric key has a documented range (:data:`RANGES`), checked once at load time for
every command and `config show`; a value outside it, NaN or infinite, is an error naming the
key, its range and where the value came from. Nothing is clipped silently.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmrtrack.app.errors import UserError
from wmrtrack.calibration.marker_spec import MarkerSpec
from wmrtrack.control.model import RobotParams
from wmrtrack.control.reference import SpeedProfile
from wmrtrack.control.types import Gains, Limits
from wmrtrack.vision.path_line import PathSettings, TapeSpec

DATA_DIR = Path(__file__).resolve().parents[1] / "data"
DEFAULT_CONFIG = DATA_DIR / "default.toml"


@dataclass(frozen=True)
class Range:
    """The allowed values of one numeric config key: ``lo`` … ``hi`` in ``unit``.

    ``open_lo`` / ``open_hi`` exclude the bound itself (``(0, 10]``: 0 is not allowed).
    """

    lo: float
    hi: float
    unit: str = ""
    open_lo: bool = False
    open_hi: bool = False

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if not math.isfinite(value):
            return False
        above = value > self.lo if self.open_lo else value >= self.lo
        below = value < self.hi if self.open_hi else value <= self.hi
        return above and below

    def __str__(self) -> str:
        def fmt(v: float) -> str:
            return f"{v:g}" if isinstance(v, float) else str(v)

        left, right = "(" if self.open_lo else "[", ")" if self.open_hi else "]"
        text = f"{left}{fmt(self.lo)}, {fmt(self.hi)}{right}"
        return f"{text} {self.unit}" if self.unit else text


def short_repr(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: a message stays one readable line even
    when a file holds a huge or nested value."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def ranged(rng: Range, kind: type = float) -> Callable[[str], Any]:
    """An argparse ``type=``: the option's text as ``kind``, refused outside ``rng``.

    Every numeric command-line option has a range, like every config key: ``--seconds inf``
    or ``--rate-hz 1e-9`` would otherwise run forever.
    """

    def parse(text: str) -> Any:
        shown = text if len(text) <= 60 else text[:59] + "…"  # a 5000-digit --seed
        try:
            value = kind(text)
        except ValueError:
            noun = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {noun}, got {shown!r}") from None
        if value not in rng:
            raise argparse.ArgumentTypeError(f"{shown} is out of range {rng}")
        return value

    parse.__name__ = kind.__name__
    return parse


VIEWER_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def viewer_url(text: str) -> str:
    """An argparse ``type=`` for ``--connect``: a rerun viewer's address. rerun raised a
    RuntimeError (a traceback) for anything else, after the run had been set up."""
    from urllib.parse import urlsplit

    if not text.startswith(VIEWER_SCHEMES) or not urlsplit(text).netloc:
        raise argparse.ArgumentTypeError(
            f"expected a viewer address like rerun+http://HOST:9876/proxy, got {text!r}"
        )
    return text


def _pos(hi: float, unit: str = "") -> Range:
    """(0, hi]: a positive quantity with an upper bound that still makes physical sense."""
    return Range(0.0, hi, unit, open_lo=True)


# The documented range of every numeric key (for tuples: of each element). The upper
# bounds are far beyond this robot's numbers yet keep a typo (1e6 for 1e-6) from making a
# command run for hours or allocate gigabytes; tests/test_config.py checks every numeric
# field has an entry.
RANGES: dict[str, Range] = {
    # robot (Table 1)
    "robot.half_axle_m": _pos(1.0, "m"),
    "robot.point_offset_m": Range(0.0, 1.0, "m"),
    "robot.com_offset_m": Range(-1.0, 1.0, "m"),
    "robot.wheel_radius_m": _pos(0.5, "m"),
    "robot.body_mass_kg": _pos(1000.0, "kg"),
    "robot.wheel_mass_kg": _pos(100.0, "kg"),
    "robot.wheel_inertia_axle_kgm2": _pos(10.0, "kg·m²"),
    "robot.body_inertia_kgm2": _pos(1000.0, "kg·m²"),
    "robot.wheel_inertia_diam_kgm2": _pos(10.0, "kg·m²"),
    "robot.wheel_radius_right_m": _pos(0.5, "m"),
    "robot.wheel_radius_left_m": _pos(0.5, "m"),
    "robot.viscous_right_nmsprad": Range(0.0, 10.0, "N·m·s/rad"),
    "robot.viscous_left_nmsprad": Range(0.0, 10.0, "N·m·s/rad"),
    "robot.coulomb_right_nm": Range(0.0, 10.0, "N·m"),
    "robot.coulomb_left_nm": Range(0.0, 10.0, "N·m"),
    # gains (eq. 23, 25)
    "gains.k1": _pos(1e3, "1/s"),
    "gains.k2": _pos(1e6, "1/m²"),
    "gains.k3": _pos(1e3, "1/s"),
    "gains.k4": _pos(1e4, "1/s"),
    # limits
    "limits.v_max_mps": _pos(10.0, "m/s"),
    "limits.omega_max_radps": _pos(100.0, "rad/s"),
    "limits.torque_max_nm": _pos(100.0, "N·m"),
    # reference
    "reference.speed_mps": _pos(5.0, "m/s"),
    "reference.decel_mps2": _pos(50.0, "m/s²"),
    # rates: the sim steps at these, so a huge rate is a run that never ends
    "rates.camera_hz": Range(1.0, 1000.0, "Hz"),
    "rates.telemetry_hz": Range(1.0, 2000.0, "Hz"),
    "rates.plant_hz": Range(10.0, 10_000.0, "Hz"),
    # safety
    "safety.marker_timeout_s": _pos(10.0, "s"),
    "safety.telemetry_stale_s": _pos(10.0, "s"),
    "safety.camera_stall_periods": Range(1.0, 100.0, "periods"),
    "safety.settle_at_end_s": _pos(60.0, "s"),
    "safety.end_speed_mps": _pos(1.0, "m/s"),
    "safety.max_wheel_speed_radps": Range(0.0, 1000.0, "rad/s"),  # 0: from the limits
    "safety.path_check_period_s": Range(0.0, 60.0, "s"),  # 0: no re-check
    "safety.path_moved_m": _pos(0.1, "m"),
    "safety.command_lag_s": _pos(10.0, "s"),
    # sim
    "sim.seed": Range(0, 2**32 - 1),
    "sim.pose_noise_m": Range(0.0, 1.0, "m"),
    "sim.heading_noise_rad": Range(0.0, math.pi, "rad"),
    "sim.mass_factor": Range(0.01, 100.0),
    "sim.inertia_factor": Range(0.01, 100.0),
    "sim.viscous_v_nspm": Range(0.0, 1000.0, "N·s/m"),
    "sim.viscous_omega_nmsprad": Range(0.0, 1000.0, "N·m·s/rad"),
    "sim.disturbance_force_n": Range(-1000.0, 1000.0, "N"),
    "sim.disturbance_moment_nm": Range(-1000.0, 1000.0, "N·m"),
    "sim.motor_torque_max_nm": _pos(100.0, "N·m"),
    "sim.telemetry_noise_radps": Range(0.0, 100.0, "rad/s"),
    "sim.camera_latency_s": Range(0.0, 1.0, "s"),
    "sim.frame_jitter_s": Range(0.0, 0.1, "s"),
    "sim.frame_drop": Range(0.0, 0.9),
    "sim.wheel_radius_error_right": Range(-0.5, 0.5),
    "sim.wheel_radius_error_left": Range(-0.5, 0.5),
    "sim.half_axle_error": Range(-0.5, 0.5),
    "sim.wheel_slip_noise": Range(0.0, 0.5),
    "sim.encoder_counts_per_rev": Range(0, 1_000_000, "counts"),
    # delay compensation and wheel-speed estimation
    "estimator.odometry_horizon_s": Range(0.1, 10.0, "s"),
    "estimator.wheel_speed_cutoff_hz": Range(0.0, 1000.0, "Hz"),
    # marker
    "marker.marker_id": Range(0, 999),
    "marker.size_m": _pos(1.0, "m"),
    "marker.height_m": Range(0.0, 2.0, "m"),
    "marker.offset_m": Range(-1.0, 1.0, "m"),
    "marker.yaw_rad": Range(-math.pi, math.pi, "rad"),
    # tape
    "tape.width_m": _pos(0.5, "m"),
    "tape.color_bgr": Range(0, 255),
    "tape.contrast": Range(0.0, 1.0, open_lo=True, open_hi=True),
    # path detection
    "path_detection.step_m": _pos(0.1, "m"),
    "path_detection.smooth_m": Range(0.0, 0.1, "m"),
    "path_detection.max_gap_m": _pos(5.0, "m"),
    "path_detection.min_fragment_m": _pos(5.0, "m"),
    "path_detection.max_turn_into_gap_deg": Range(0.0, 180.0, "deg"),
    "path_detection.topology_scale": _pos(1.0),
    "path_detection.min_path_m": _pos(100.0, "m"),
    "path_detection.max_start_distance_m": _pos(10.0, "m"),
    # live camera
    "camera.width": Range(16, 16384, "px"),
    "camera.height": Range(16, 16384, "px"),
    "camera.fps": Range(1.0, 1000.0, "Hz"),
    "camera.exposure": Range(-1e6, 1e6, "camera units"),
    "camera.stall_timeout_s": _pos(10.0, "s"),
    "camera.latency_s": Range(0.0, 1.0, "s"),
    # synthetic camera
    "synthetic.width": Range(16, 8192, "px"),
    "synthetic.height": Range(16, 8192, "px"),
    "synthetic.fps": Range(1.0, 1000.0, "Hz"),
    "synthetic.position_m": Range(-100.0, 100.0, "m"),
    "synthetic.tilt_deg": Range(0.0, 89.0, "deg"),
    "synthetic.yaw_deg": Range(-360.0, 360.0, "deg"),
    "synthetic.focal_px": _pos(1e5, "px"),
    "synthetic.distortion": Range(-10.0, 10.0),
    "synthetic.noise_sigma": Range(0.0, 255.0, "grey levels"),
    "synthetic.blur_px": Range(0.0, 50.0, "px"),
    "synthetic.jpeg_quality": Range(0, 100),
    # outputs
    "record.jpeg_quality": Range(0, 100),
    "viewer.image_every_n_frames": Range(1, 1000, "frames"),
    "viewer.image_scale": _pos(1.0),
    "viewer.jpeg_quality": Range(1, 100),
    # calibrate check: floor error beyond which the camera has moved
    "calibration.check_tolerance_mm": _pos(1000.0, "mm"),
}

# tuple keys whose length may differ from the default's
TUPLE_LENGTHS: dict[str, tuple[int, ...]] = {"synthetic.distortion": (4, 5, 8)}


@dataclass(frozen=True)
class Rates:
    camera_hz: float = 30.0
    telemetry_hz: float = 200.0
    plant_hz: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("camera_hz", "telemetry_hz", "plant_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class Estimator:
    """How the loop estimates the present from late, coarse measurements."""

    # carry each camera pose from its capture time to now by wheel odometry (eq. 6, 18)
    delay_compensation: bool = True
    # run the kinematic law on every wheel-speed sample (on a freshly carried pose) rather
    # than once per frame; only with delay_compensation
    outer_at_telemetry_rate: bool = True
    odometry_horizon_s: float = 0.5  # [s] wheel odometry kept (at least)
    # [Hz] bandwidth of the twist observer against encoder quantisation (app/wheel_speed.py); 0: raw
    wheel_speed_cutoff_hz: float = 5.0


# A wheel speed beyond the limits by this factor is no measurement the loop may believe
WHEEL_SPEED_MARGIN = 1.5


@dataclass(frozen=True)
class Safety:
    marker_timeout_s: float = 0.2
    telemetry_stale_s: float = 0.05
    # no frame for this many periods is a stall: 3.5 lets two frames in a row be lost (a
    # gap of 3 periods ± jitter), as USB cameras do, and stops at the third
    camera_stall_periods: float = 3.5
    settle_at_end_s: float = 1.0
    end_speed_mps: float = 0.005
    # [rad/s] telemetry with a faster wheel is implausible; 0: derived from the limits,
    # see wheel_speed_limit_radps
    max_wheel_speed_radps: float = 0.0
    # live runs re-check the path against the frame this often [s] (0: never), and stop
    # (path_moved) when the visible tape lies farther than path_moved_m from it
    path_check_period_s: float = 1.0
    path_moved_m: float = 0.005
    # [s] the board applying a command the host sent longer ago than this is a stop
    # (link_lagging): as long as the board's own watchdog, since a torque that old is as
    # wrong as none, and the watchdog cannot see it (late commands keep it fed)
    command_lag_s: float = 0.1

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name in ("max_wheel_speed_radps", "path_check_period_s"):
                if not (math.isfinite(value) and value >= 0):
                    zero = "off" if name == "path_check_period_s" else "from the limits"
                    raise ValueError(f"{name} must be ≥ 0 (0: {zero}), got {value!r}")
            elif not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")


# the laws `--controller` / control.controller chooses between (control/controllers.py)
CONTROLLERS = ("paper", "paper-exact", "kanayama", "rpp", "stanley")


@dataclass(frozen=True)
class ControlSettings:
    """Which tracking law the loop runs, and how."""

    # "paper": eq. 23 (+ the heading lag when curvature_lag) and eq. 25/12; "paper-exact":
    # eq. 23 as published whatever curvature_lag says
    controller: str = "paper"
    # feed eq. 23 the heading lag e₃*(s) the offset point needs (control/heading_lag.py)
    curvature_lag: bool = True

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"control.controller must be one of {', '.join(CONTROLLERS)}, "
                f"got {self.controller!r}"
            )

    @property
    def uses_heading_lag(self) -> bool:
        return self.curvature_lag and self.controller == "paper"


@dataclass(frozen=True)
class SimSettings:
    seed: int = 0
    pose_noise_m: float = 0.0
    heading_noise_rad: float = 0.0
    mass_factor: float = 1.0
    inertia_factor: float = 1.0
    viscous_v_nspm: float = 0.0
    viscous_omega_nmsprad: float = 0.0
    disturbance_force_n: float = 0.0
    disturbance_moment_nm: float = 0.0
    motor_torque_max_nm: float = 5.0
    link: str = "protocol"  # "protocol": host ↔ emulated board codec; "direct": no protocol
    telemetry_noise_radps: float = 0.0
    # the simulated camera's timing: what it really has (camera.latency_s is what the loop
    # assumes, and follows this unless set)
    camera_latency_s: float = 2.0 / 30.0  # [s] exposure → frame at the loop (2 frames)
    frame_jitter_s: float = 0.003  # [s] ± uniform on that latency
    frame_drop: float = 0.0  # probability that a frame never arrives
    # the simulated robot's odometry: true wheel geometry off the model by these fractions,
    # wheel slip, and the board's encoders (0: ideal speeds, no counting)
    wheel_radius_error_right: float = 0.0
    wheel_radius_error_left: float = 0.0
    half_axle_error: float = 0.0
    wheel_slip_noise: float = 0.0
    encoder_counts_per_rev: int = 1024

    def __post_init__(self) -> None:
        if self.link not in ("protocol", "direct"):
            raise ValueError(f"sim.link must be 'protocol' or 'direct', got {self.link!r}")


@dataclass(frozen=True)
class LiveCamera:
    """The real camera of `wmrtrack run` (V4L2 device index, /dev/video*, or a URL/file)."""

    device: str = "0"
    width: int = 1280
    height: int = 720
    fps: float = 30.0
    exposure: float | None = None  # camera units; absent = auto exposure
    stall_timeout_s: float = 0.1  # no frame for this long = stalled (≈ 3 frame periods)
    # [s] exposure → grab latency the loop assumes (live and sim); absent: 2 frame periods
    # live (a typical USB webcam), the simulated camera's own latency in sim
    latency_s: float | None = None


@dataclass(frozen=True)
class SyntheticCamera:
    """The renderer standing in for the camera in `wmrtrack sim` and `--camera synthetic`."""

    width: int = 1280
    height: int = 720
    fps: float = 30.0
    position_m: tuple[float, float, float] = (0.65, 0.35, 2.0)  # camera centre over the floor
    tilt_deg: float = 8.5  # optical axis from straight down
    yaw_deg: float = 90.0  # floor heading the camera tilts toward (90: +y is image up)
    focal_px: float = 1100.0
    distortion: tuple[float, float, float, float, float] = (-0.12, 0.03, 0.0, 0.0, 0.0)
    noise_sigma: float = 2.0  # "mild" degradation: sensor noise [grey levels]
    blur_px: float = 0.6  # defocus blur sigma [px]
    motion_blur: bool = True
    jpeg_quality: int = 0  # 0: no JPEG round trip


@dataclass(frozen=True)
class Recording:
    image_format: str = "png"  # png: lossless; jpg: smaller
    jpeg_quality: int = 95

    def __post_init__(self) -> None:
        if self.image_format not in ("png", "jpg"):
            raise ValueError(f"image_format must be 'png' or 'jpg', got {self.image_format!r}")


@dataclass(frozen=True)
class Viewer:
    image_every_n_frames: int = 2  # camera images to the rerun recording: every n-th frame
    image_scale: float = 0.5  # downscale before JPEG compression
    jpeg_quality: int = 80


@dataclass(frozen=True)
class CalibrationSettings:
    """`wmrtrack calibrate check`: the camera has moved when the floor board's corners come
    out further than this from where they were calibrated (its pixel counterpart: the same
    distance seen at the board, tolerance · f / depth)."""

    check_tolerance_mm: float = 2.0  # [mm]


@dataclass(frozen=True)
class Config:
    robot: RobotParams = field(default_factory=RobotParams)
    gains: Gains = field(default_factory=Gains)
    control: ControlSettings = field(default_factory=ControlSettings)
    limits: Limits = field(default_factory=Limits)
    reference: SpeedProfile = field(default_factory=SpeedProfile)
    rates: Rates = field(default_factory=Rates)
    safety: Safety = field(default_factory=Safety)
    sim: SimSettings = field(default_factory=SimSettings)
    estimator: Estimator = field(default_factory=Estimator)
    marker: MarkerSpec = field(default_factory=MarkerSpec)
    tape: TapeSpec = field(default_factory=TapeSpec)
    path_detection: PathSettings = field(default_factory=PathSettings)
    camera: LiveCamera = field(default_factory=LiveCamera)
    synthetic: SyntheticCamera = field(default_factory=SyntheticCamera)
    record: Recording = field(default_factory=Recording)
    viewer: Viewer = field(default_factory=Viewer)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)


def assumed_latency_s(cfg: Config, simulated: bool) -> float:
    """The camera latency [s] the loop assumes: ``camera.latency_s`` when set, else the
    simulated camera's in sim and two frame periods live."""
    if cfg.camera.latency_s is not None:
        return cfg.camera.latency_s
    return cfg.sim.camera_latency_s if simulated else 2.0 / cfg.rates.camera_hz


def with_assumed_latency(cfg: Config, simulated: bool) -> Config:
    """``cfg`` with ``camera.latency_s`` set to what the loop assumes (see above)."""
    camera = dataclasses.replace(cfg.camera, latency_s=assumed_latency_s(cfg, simulated))
    return dataclasses.replace(cfg, camera=camera)


def with_video_rate(cfg: Config, fps_hz: float, video: object, hint: str = "") -> Config:
    """``cfg`` with the loop's camera rate set to a video file's own (stall detection, the
    frame period); refused like any ``rates.camera_hz`` outside its range. A container that
    claims 1e-9 or 1e6 fps (or ``--fps`` saying so) made a replay drop all frames but the
    first and exit 0."""
    rng = RANGES["rates.camera_hz"]
    if fps_hz not in rng:
        raise UserError(
            f"{video}: frame rate {fps_hz:g} Hz is out of range {rng} (rates.camera_hz){hint}"
        )
    return dataclasses.replace(cfg, rates=dataclasses.replace(cfg.rates, camera_hz=fps_hz))


def wheel_speed_limit_radps(cfg: Config) -> float:
    """The fastest wheel speed [rad/s] a plausible telemetry sample may report.

    ``safety.max_wheel_speed_radps`` when set, else derived from the limits: the outer wheel
    of a robot at v_max turning at ω_max spins at (v_max + b·ω_max)/r, and the torque loop
    may overshoot that a little, hence the margin:

    .. math:: \\Omega_{max} = 1.5\\,(v_{max} + b\\,\\omega_{max}) / r

    (≈ 48.9 rad/s for the paper's robot and the default limits).
    """
    if cfg.safety.max_wheel_speed_radps > 0:
        return cfg.safety.max_wheel_speed_radps
    lim, robot = cfg.limits, cfg.robot
    return (
        WHEEL_SPEED_MARGIN
        * (lim.v_max_mps + robot.half_axle_m * lim.omega_max_radps)
        / robot.wheel_radius_m
    )


Origins = dict[str, str]  # dotted key -> where its value came from (file, --set, ...)


def _origin(origins: Origins, key: str) -> str:
    """The layer that set ``key`` (or the nearest table above it), as a message prefix."""
    parts = key.split(".")
    for n in range(len(parts), 0, -1):
        where = origins.get(".".join(parts[:n]))
        if where:
            return f"{where}: "
    return ""


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_range(key: str, value: object, origins: Origins) -> None:
    rng = RANGES.get(key)
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if not _is_number(v):
            continue
        if rng is None:
            if not math.isfinite(v):
                raise UserError(f"{_origin(origins, key)}{key} must be finite, got {short_repr(v)}")
            continue
        if v not in rng:
            raise UserError(
                f"{_origin(origins, key)}{key} = {short_repr(v)} is out of range {rng}"
                + (" (each element)" if isinstance(value, tuple) else "")
            )


def _field_types(cls: type) -> dict[str, str]:
    return {f.name: str(f.type) for f in dataclasses.fields(cls)}


def _coerce(sub: str, value: Any, default: Any, annotation: str, origins: Origins) -> Any:
    """``value`` as the field's type (ints for floats, lists for tuples), or a UserError."""
    where = _origin(origins, sub)
    if default is None:
        # optional fields: the annotation says what may stand there instead of nothing
        if value is None:
            return None  # a recording's config.json writes an absent value as null
        if "tuple" in annotation:
            n = annotation.count("int") + annotation.count("float")
            ints = "int" in annotation
            if not (
                isinstance(value, list | tuple)
                and len(value) == n
                and all(isinstance(v, int) if ints else _is_number(v) for v in value)
                and not any(isinstance(v, bool) for v in value)
            ):
                kind = "integers" if ints else "numbers"
                raise UserError(
                    f"{where}{sub}: expected a list of {n} {kind}, got {short_repr(value)}"
                )
            return tuple(value)
        if "float" in annotation:
            if not _is_number(value):
                raise UserError(f"{where}{sub}: expected float, got {short_repr(value)}")
            return float(value)
        return value
    if isinstance(default, float) and _is_number(value):
        return float(value)
    if isinstance(default, tuple):
        lengths = TUPLE_LENGTHS.get(sub, (len(default),))
        if not (isinstance(value, list | tuple) and len(value) in lengths):
            want = " or ".join(map(str, lengths))
            raise UserError(
                f"{where}{sub}: expected a list of {want} numbers, got {short_repr(value)}"
            )
        kind = type(default[0]) if default else float
        items = []
        for v in value:
            if not _is_number(v) or (kind is int and not isinstance(v, int)):
                raise UserError(
                    f"{where}{sub}: expected {kind.__name__} elements, got {short_repr(value)}"
                )
            items.append(kind(v))
        return tuple(items)
    if type(value) is not type(default):
        raise UserError(f"{where}{sub}: expected {type(default).__name__}, got {short_repr(value)}")
    return value


def _build(cls: type, values: Any, where: str, origins: Origins | None = None) -> Any:
    """Instantiate dataclass ``cls`` from a dict, recursing into nested dataclasses.

    Every config dataclass has defaults, so the default instance gives each field's type;
    each numeric value is checked against :data:`RANGES` before the dataclass sees it.
    """
    origins = origins or {}
    if not isinstance(values, dict):
        raise UserError(
            f"{_origin(origins, where)}{where or 'config'}: "
            f"expected a table, got {short_repr(values)}"
        )
    defaults = cls()
    types = _field_types(cls)
    known = list(types)
    unknown = sorted(set(values) - set(known))
    if unknown:
        key = f"{where}.{unknown[0]}" if where else unknown[0]
        raise UserError(
            f"{_origin(origins, key)}{where or 'config'}: unknown key {unknown[0]!r} "
            f"(known: {', '.join(known)})"
        )
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = getattr(defaults, name)
        sub = f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, sub, origins)
            continue
        value = _coerce(sub, value, default, types[name], origins)
        _check_range(sub, value, origins)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise UserError(f"{_origin(origins, where)}{where or 'config'}: {exc}") from None


def _merge(
    base: dict[str, Any],
    over: dict[str, Any],
    origins: Origins | None = None,
    source: str = "",
    prefix: str = "",
) -> dict[str, Any]:
    """``over`` layered on ``base``; each leaf key ``over`` sets is recorded in ``origins``."""
    out = dict(base)
    for k, v in over.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v, origins, source, key)
            continue
        out[k] = v
        if origins is not None:
            origins[key] = source
    return out


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file as a dict; a UserError for anything else (missing, a folder or a FIFO,
    not UTF-8, not TOML)."""
    path = Path(path)
    if path.exists() and not path.is_file():
        # opening a FIFO would block until a writer comes: refuse anything but a file
        raise UserError(f"{path}: not a regular file")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        # read for configs, scenarios, plant files and sweep specs alike: no kind named
        raise UserError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: not UTF-8 at byte {exc.start}") from None
    except ValueError as exc:
        # int() inside tomllib refuses an integer of more than 4300 digits (a ValueError
        # that is not a TOMLDecodeError)
        raise UserError(f"{path}: not valid TOML: {str(exc).split(';')[0]}") from None
    except RecursionError:
        raise UserError(f"{path}: not valid TOML: nested too deeply") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror}") from None


def parse_override(text: str) -> dict[str, Any]:
    """``section.key=value`` (value in TOML syntax) → nested dict."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise UserError(f"--set expects section.key=value, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except (ValueError, RecursionError):
        # a bare word is a string; ValueError, not only TOMLDecodeError: an integer of more
        # than 4300 digits is refused by int() inside tomllib
        value = raw
    out: dict[str, Any] = {}
    node = out
    parts = key.strip().split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return out


def load_config(
    path: Path | None = None,
    overrides: list[str] | None = None,
    base: dict[str, Any] | None = None,
    base_name: str = "",
) -> Config:
    """The default config (or ``base``, e.g. a recording's, read from ``base_name``), then
    ``path`` on top of it, then each ``section.key=value``.

    Raises
    ------
    UserError
        A file that is not TOML, an unknown key, a wrong type, a value out of its range in
        :data:`RANGES`; the message names the key and the file or ``--set`` it came from.
    """
    origins: Origins = {}
    data = read_toml(DEFAULT_CONFIG) if base is None else {}
    if base is not None:
        if not isinstance(base, dict):
            raise UserError(f"{base_name or 'config'}: expected a table, got {type(base).__name__}")
        if "control" not in base:
            # recorded before [control] existed: the loop then ran eq. 23 as published
            base = {**base, "control": {"curvature_lag": False}}
        data = _merge(data, base, origins, base_name)
    if path is not None:
        data = _merge(data, read_toml(Path(path)), origins, str(path))
    for text in overrides or []:
        data = _merge(data, parse_override(text), origins, "--set")
    return _build(Config, data, "", origins)


def add_config_arguments(parser, over: str = "data/default.toml") -> None:
    """``--config FILE`` and repeatable ``--set section.key=value``, as every command has."""
    parser.add_argument("--config", type=Path, help=f"TOML file over {over}")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one config value (repeatable)",
    )


def add_controller_argument(parser) -> None:
    """``--controller NAME``: control.controller for this run (sim, run)."""
    parser.add_argument(
        "--controller",
        choices=CONTROLLERS,
        help="tracking law (default: control.controller, 'paper'); paper-exact: eq. 23 as "
        "published, without the heading lag",
    )


def controller_overrides(args) -> list[str]:
    """The ``--set`` equivalent of ``--controller`` (empty when not given)."""
    name = getattr(args, "controller", None)
    return [] if name is None else [f"control.controller={name!r}"]


def config_as_dict(cfg: Config) -> dict[str, Any]:
    return dataclasses.asdict(cfg)
