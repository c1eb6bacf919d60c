"""Scenario files: the path to follow and where the robot starts (data/scenarios/*.toml)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmrtrack.app.config import DATA_DIR, Range, read_toml, short_repr
from wmrtrack.app.errors import UserError
from wmrtrack.control.laws import pose_from_tracking_point
from wmrtrack.control.path import Arc, Line, PathError, ReferencePath
from wmrtrack.control.types import Pose

SCENARIO_DIR = DATA_DIR / "scenarios"


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    path: ReferencePath
    start_point_xy_m: tuple[float, float]  # point P at t = 0
    start_heading_rad: float

    def start_pose(self, point_offset_m: float) -> Pose:
        """The axle-midpoint pose that puts P (eq. 15) at the scenario's start point."""
        x, y = self.start_point_xy_m
        return pose_from_tracking_point(x, y, self.start_heading_rad, point_offset_m)


# The documented range of every scenario number. A room-sized floor and a few turns: a
# 1000 km line or a 10⁶° arc would be sampled every millimetre and never finish.
MAX_PATH_M = 100.0  # [m] total path length
MAX_SEGMENTS = 1000
RANGES: dict[str, Range] = {
    "duration_s": Range(0.0, 3600.0, "s", open_lo=True),
    "line_m": Range(0.001, MAX_PATH_M, "m"),
    "arc_radius_m": Range(0.001, MAX_PATH_M, "m"),
    "arc_angle_deg": Range(-720.0, 720.0, "deg"),  # and not 0
    "xy_m": Range(-100.0, 100.0, "m"),
    "heading_deg": Range(-360.0, 360.0, "deg"),
}
TABLE_KEYS = {
    "": {"name", "duration_s", "path", "robot_start"},
    "path": {"start_xy_m", "start_heading_deg", "segments"},
    "robot_start": {"point_xy_m", "heading_deg"},
}


def _number(raw: Any, where: str, rng: Range) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise UserError(f"{where}: expected a number, got {short_repr(raw)}")
    if raw not in rng:
        raise UserError(f"{where} = {short_repr(raw)} is out of range {rng}")
    return float(raw)


def _table(raw: Any, where: str, known: set[str]) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise UserError(f"{where}: expected a table, got {short_repr(raw)}")
    unknown = sorted(set(raw) - known)
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    return raw


def _required(table: dict[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise UserError(f"{where}: missing key {key!r}")
    return table[key]


def _segment(raw: Any, where: str) -> Line | Arc:
    if not isinstance(raw, dict):
        raise UserError(f"{where}: a segment is a table like {{ line_m = 0.5 }}")
    keys = set(raw)
    if keys == {"line_m"}:
        return Line(_number(raw["line_m"], f"{where}.line_m", RANGES["line_m"]))
    if keys == {"arc_radius_m", "arc_angle_deg"}:
        radius = _number(raw["arc_radius_m"], f"{where}.arc_radius_m", RANGES["arc_radius_m"])
        angle = _number(raw["arc_angle_deg"], f"{where}.arc_angle_deg", RANGES["arc_angle_deg"])
        if angle == 0.0:
            raise UserError(
                f"{where}.arc_angle_deg: must not be 0 (range {RANGES['arc_angle_deg']})"
            )
        return Arc(radius, math.radians(angle))
    raise UserError(
        f"{where}: unknown segment keys {sorted(keys)} "
        "(use line_m, or arc_radius_m with arc_angle_deg)"
    )


def _length_m(seg: Line | Arc) -> float:
    return seg.length_m if isinstance(seg, Line) else seg.radius_m * abs(seg.angle_rad)


def _pair(raw: Any, where: str) -> tuple[float, float]:
    if not (isinstance(raw, list) and len(raw) == 2):
        raise UserError(f"{where}: expected [x, y] in metres, got {short_repr(raw)}")
    return (
        _number(raw[0], f"{where}[0]", RANGES["xy_m"]),
        _number(raw[1], f"{where}[1]", RANGES["xy_m"]),
    )


def scenario_path(name_or_file: str) -> Path:
    """A bare name means data/scenarios/NAME.toml; anything else is a file path."""
    p = Path(name_or_file)
    if p.suffix == "" and not p.exists():
        p = SCENARIO_DIR / f"{name_or_file}.toml"
        if not p.exists():
            known = ", ".join(sorted(f.stem for f in SCENARIO_DIR.glob("*.toml")))
            raise UserError(f"unknown scenario {name_or_file!r} (built in: {known})")
    elif not p.exists():
        raise UserError(f"scenario file not found: {p}")
    return p


def load_scenario(name_or_file: str) -> Scenario:
    """Read and check a scenario; every problem is a UserError naming the file and key."""
    path = scenario_path(name_or_file)
    data = _table(read_toml(path), str(path), TABLE_KEYS[""])
    p = _table(_required(data, "path", str(path)), f"{path}: path", TABLE_KEYS["path"])
    start = _table(
        _required(data, "robot_start", str(path)), f"{path}: robot_start", TABLE_KEYS["robot_start"]
    )
    raw_segments = _required(p, "segments", f"{path}: path")
    if not (isinstance(raw_segments, list) and 1 <= len(raw_segments) <= MAX_SEGMENTS):
        raise UserError(f"{path}: path.segments: expected a list of 1 to {MAX_SEGMENTS} segments")
    segments = [_segment(s, f"{path}: path.segments[{i}]") for i, s in enumerate(raw_segments)]
    total_m = sum(_length_m(seg) for seg in segments)
    if total_m > MAX_PATH_M:
        raise UserError(
            f"{path}: path.segments: the path is {total_m:.4g} m long, "
            f"out of range (0, {MAX_PATH_M:g}] m"
        )
    heading = _number(
        p.get("start_heading_deg", 0.0), f"{path}: path.start_heading_deg", RANGES["heading_deg"]
    )
    duration = _number(data.get("duration_s", 20.0), f"{path}: duration_s", RANGES["duration_s"])
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise UserError(f"{path}: name: expected a string, got {short_repr(name)}")
    point = _pair(
        _required(start, "point_xy_m", f"{path}: robot_start"), f"{path}: robot_start.point_xy_m"
    )
    robot_heading = _number(
        start.get("heading_deg", 0.0), f"{path}: robot_start.heading_deg", RANGES["heading_deg"]
    )
    try:
        ref = ReferencePath.from_segments(
            _pair(_required(p, "start_xy_m", f"{path}: path"), f"{path}: path.start_xy_m"),
            math.radians(heading),
            segments,
        )
    except PathError as exc:
        raise UserError(f"{path}: path: {exc}") from None
    return Scenario(
        name=name,
        duration_s=duration,
        path=ref,
        start_point_xy_m=point,
        start_heading_rad=math.radians(robot_heading),
    )
