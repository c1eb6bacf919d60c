"""`sim --plant FILE`: the simulated robot's true values, under the config's key names.

The file holds a ``[robot]`` table (any of its keys: masses, inertias, each wheel's radius
and friction, ...), optionally ``[sim] camera_latency_s``, the camera's true latency, and
``[marker] offset_m, yaw_rad``, where the marker really sits (the renderer draws it there).
Robot keys it leaves out are Table 1's (data/default.toml), never the controller's: the
plant must stay the same robot whatever model the controller is given (`--config` with
what `identify` measured); a latency it leaves out is the simulated camera's of the
controller's configuration (``--latency-frames`` and the like). The controller keeps its
own configuration, so the plant differs from the model by values alone. The older ways of
making the plant differ (``sim.mass_factor``, ``sim.inertia_factor``, the relative
odometry-error keys) would say the same thing twice, so with a plant file they are an error.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from wmrtrack.app.config import Config, load_config, read_toml
from wmrtrack.app.errors import UserError
from wmrtrack.app.sim.loop import PlantTruth

PLANT_SIM_KEYS = ("camera_latency_s",)
PLANT_MARKER_KEYS = ("offset_m", "yaw_rad")
# the controller's keys that a plant file replaces, with their neutral values
EXCLUSIVE = {
    "mass_factor": 1.0,
    "inertia_factor": 1.0,
    "wheel_radius_error_right": 0.0,
    "wheel_radius_error_left": 0.0,
    "half_axle_error": 0.0,
}


def load_plant(path: Path, cfg: Config) -> PlantTruth:
    """The plant of ``path`` over the controller's ``cfg`` (see the module docstring).

    Raises
    ------
    UserError
        A file that is not TOML, a table or key other than ``[robot]`` and
        ``sim.camera_latency_s``, a value out of its range, or a controller config that also
        sets one of :data:`EXCLUSIVE`.
    """
    for key, neutral in EXCLUSIVE.items():
        value = getattr(cfg.sim, key)
        if value != neutral:
            raise UserError(
                f"--plant: sim.{key} = {value!r} is an error with a plant file "
                "(put the simulated robot's true values in the plant file instead)"
            )
    data = read_toml(path)
    extra = sorted(set(data) - {"robot", "sim", "marker"})
    if extra:
        raise UserError(
            f"{path}: unknown table {extra[0]!r} (a plant file has [robot], [sim] and [marker])"
        )
    marker = data.get("marker", {})
    if not isinstance(marker, dict) or set(marker) - set(PLANT_MARKER_KEYS):
        bad = sorted(set(marker) - set(PLANT_MARKER_KEYS)) if isinstance(marker, dict) else [""]
        raise UserError(
            f"{path}: marker.{bad[0]} has no place in a plant file (its [marker] holds only "
            f"{', '.join(PLANT_MARKER_KEYS)}: where the marker really sits)"
        )
    sim = data.get("sim", {})
    if not isinstance(sim, dict) or set(sim) - set(PLANT_SIM_KEYS):
        bad = sorted(set(sim) - set(PLANT_SIM_KEYS)) if isinstance(sim, dict) else ["sim"]
        raise UserError(
            f"{path}: sim.{bad[0]} has no place in a plant file (its [sim] holds only "
            f"{', '.join(PLANT_SIM_KEYS)})"
        )
    plant = load_config(path)
    latency_s = (
        plant.sim.camera_latency_s if "camera_latency_s" in sim else cfg.sim.camera_latency_s
    )
    mount = None
    if marker:
        mount = dataclasses.replace(cfg.marker, **{k: getattr(plant.marker, k) for k in marker})
    return PlantTruth(plant.robot, latency_s, mount)
