"""Configuration: defaults are the paper's, files and --set layer over them, `config show`
prints TOML that loads back to the same configuration, unknown keys are errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from wmrtrack.app.config import load_config
from wmrtrack.app.errors import UserError


def test_defaults_are_the_papers() -> None:
    c = load_config()
    assert (c.gains.k1, c.gains.k2, c.gains.k3, c.gains.k4) == (0.5, 1000.0, 0.05, 50.0)
    assert c.reference.speed_mps == 0.1
    assert (c.robot.half_axle_m, c.robot.wheel_radius_m, c.robot.point_offset_m) == (
        0.105,
        0.025,
        0.08,
    )
    assert c.safety.marker_timeout_s == 0.2 and c.safety.telemetry_stale_s == 0.05


def test_config_show_round_trips(tmp_path: Path) -> None:
    shown = subprocess.run(
        [
            sys.executable,
            "-m",
            "wmrtrack.app.cli",
            "config",
            "show",
            "--set",
            "gains.k2=500",
            "--set",
            "marker.offset_m=[0.02, -0.01]",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    f = tmp_path / "c.toml"
    f.write_text(shown)
    again = load_config(f)
    assert again == load_config(overrides=["gains.k2=500", "marker.offset_m=[0.02, -0.01]"])
    assert again.gains.k2 == 500.0 and again.marker.offset_m == (0.02, -0.01)


@pytest.mark.parametrize(
    "override",
    ["gains.k9=1", "nosuch.x=1", "rates.camera_hz='fast'", "record.image_format='gif'", "k1=3"],
)
def test_bad_values_are_user_errors(override: str) -> None:
    with pytest.raises(UserError):
        load_config(overrides=[override])
