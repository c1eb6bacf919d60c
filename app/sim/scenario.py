"""Scenario files: the path to follow and where the robot starts (data/scenarios/*.toml)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmrtrack.app.config import DATA_DIR, read_toml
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


def _segment(raw: Any, where: str) -> Line | Arc:
    if not isinstance(raw, dict):
        raise UserError(f"{where}: a segment is a table like {{ line_m = 0.5 }}")
    keys = set(raw)
    if keys == {"line_m"}:
        return Line(float(raw["line_m"]))
    if keys == {"arc_radius_m", "arc_angle_deg"}:
        return Arc(float(raw["arc_radius_m"]), math.radians(float(raw["arc_angle_deg"])))
    raise UserError(
        f"{where}: unknown segment keys {sorted(keys)} "
        "(use line_m, or arc_radius_m with arc_angle_deg)"
    )


def _pair(raw: Any, where: str) -> tuple[float, float]:
    if not (
        isinstance(raw, list) and len(raw) == 2 and all(isinstance(v, int | float) for v in raw)
    ):
        raise UserError(f"{where}: expected [x, y] in metres, got {raw!r}")
    return float(raw[0]), float(raw[1])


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
    path = scenario_path(name_or_file)
    data = read_toml(path)
    allowed = {"name", "duration_s", "path", "robot_start"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise UserError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(allowed))})")
    try:
        p = data["path"]
        start = data["robot_start"]
        segments = [_segment(s, f"{path}: path.segments[{i}]") for i, s in enumerate(p["segments"])]
        ref = ReferencePath.from_segments(
            _pair(p["start_xy_m"], f"{path}: path.start_xy_m"),
            math.radians(float(p.get("start_heading_deg", 0.0))),
            segments,
        )
        duration = float(data.get("duration_s", 20.0))
        if not duration > 0:
            raise UserError(f"{path}: duration_s must be > 0")
        return Scenario(
            name=str(data.get("name", path.stem)),
            duration_s=duration,
            path=ref,
            start_point_xy_m=_pair(start["point_xy_m"], f"{path}: robot_start.point_xy_m"),
            start_heading_rad=math.radians(float(start.get("heading_deg", 0.0))),
        )
    except KeyError as exc:
        raise UserError(f"{path}: missing key {exc.args[0]!r}") from None
    except (PathError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: {exc}") from None
