"""Configuration: one TOML file loaded once into frozen dataclasses and passed in explicitly.

Unknown sections or keys are an error (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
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
class Rates:
    camera_hz: float = 30.0
    telemetry_hz: float = 200.0
    latency_frames: int = 0
    plant_hz: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("camera_hz", "telemetry_hz", "plant_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if self.latency_frames < 0:
            raise ValueError(f"latency_frames must be ≥ 0, got {self.latency_frames}")


# A wheel speed beyond the limits by this factor is no measurement the loop may believe
WHEEL_SPEED_MARGIN = 1.5


@dataclass(frozen=True)
class Safety:
    marker_timeout_s: float = 0.2
    telemetry_stale_s: float = 0.05
    camera_stall_periods: float = 3.0
    settle_at_end_s: float = 1.0
    end_speed_mps: float = 0.005
    # [rad/s] telemetry with a faster wheel is implausible; 0: derived from the limits,
    # see wheel_speed_limit_radps
    max_wheel_speed_radps: float = 0.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name == "max_wheel_speed_radps":
                if not (math.isfinite(value) and value >= 0):
                    raise ValueError(f"{name} must be ≥ 0 (0: from the limits), got {value!r}")
            elif not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")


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
class Config:
    robot: RobotParams = field(default_factory=RobotParams)
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)
    reference: SpeedProfile = field(default_factory=SpeedProfile)
    rates: Rates = field(default_factory=Rates)
    safety: Safety = field(default_factory=Safety)
    sim: SimSettings = field(default_factory=SimSettings)
    marker: MarkerSpec = field(default_factory=MarkerSpec)
    tape: TapeSpec = field(default_factory=TapeSpec)
    path_detection: PathSettings = field(default_factory=PathSettings)
    camera: LiveCamera = field(default_factory=LiveCamera)
    synthetic: SyntheticCamera = field(default_factory=SyntheticCamera)
    record: Recording = field(default_factory=Recording)
    viewer: Viewer = field(default_factory=Viewer)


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


def _build(cls: type, values: Any, where: str) -> Any:
    """Instantiate dataclass ``cls`` from a dict, recursing into nested dataclasses.

    Every config dataclass has defaults, so the default instance gives each field's type.
    """
    if not isinstance(values, dict):
        raise UserError(f"{where}: expected a table, got {values!r}")
    defaults = cls()
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise UserError(
            f"{where or 'config'}: unknown key {unknown[0]!r} (known: {', '.join(known)})"
        )
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = getattr(defaults, name)
        sub = f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, sub)
            continue
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, list) and (default is None or isinstance(default, tuple)):
            value = tuple(
                float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value
            )
        if default is not None and type(value) is not type(default):
            raise UserError(f"{sub}: expected {type(default).__name__}, got {value!r}")
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise UserError(f"{where or 'config'}: {exc}") from None


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise UserError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror}") from None


def parse_override(text: str) -> dict[str, Any]:
    """``section.key=value`` (value in TOML syntax) → nested dict."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise UserError(f"--set expects section.key=value, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word is a string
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
) -> Config:
    """The default config (or ``base``, e.g. a recording's), then ``path`` on top of it,
    then each ``section.key=value``."""
    data = read_toml(DEFAULT_CONFIG) if base is None else base
    if path is not None:
        data = _merge(data, read_toml(Path(path)))
    for text in overrides or []:
        data = _merge(data, parse_override(text))
    return _build(Config, data, "")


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


def config_as_dict(cfg: Config) -> dict[str, Any]:
    return dataclasses.asdict(cfg)
