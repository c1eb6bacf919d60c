"""Per-wheel radii and wheel friction (issue 15): the torque law inverts the dynamics the
plant integrates, and the keys change what the controller computes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wmrtrack.app.config import load_config
from wmrtrack.control.laws import (
    computed_torque,
    forward_dynamics,
    twist_from_wheel_speeds,
    wheel_speeds_from_twist,
)
from wmrtrack.control.model import ReducedDynamics, RobotParams
from wmrtrack.control.types import Twist

MEASURED = RobotParams(
    wheel_radius_right_m=0.0255,
    wheel_radius_left_m=0.0249,
    viscous_right_nmsprad=0.004,
    viscous_left_nmsprad=0.006,
    coulomb_right_nm=0.03,
    coulomb_left_nm=0.02,
)


@pytest.mark.parametrize("params", [RobotParams(), MEASURED])
@pytest.mark.parametrize("twist", [Twist(0.1, 0.3), Twist(-0.2, 1.5), Twist(0.05, -2.0)])
def test_torque_law_inverts_the_dynamics(params: RobotParams, twist: Twist) -> None:
    u = Twist(0.7, -3.0)
    tau = computed_torque(u, twist, params)
    dv, dw = forward_dynamics(
        tau.right_nm,
        tau.left_nm,
        twist.v_mps,
        twist.omega_radps,
        ReducedDynamics.from_params(params),
    )
    assert dv == pytest.approx(u.v_mps, rel=1e-12)
    assert dw == pytest.approx(u.omega_radps, rel=1e-12)


def test_eq18_round_trip_with_unequal_radii() -> None:
    tw = Twist(0.13, -0.7)
    back = twist_from_wheel_speeds(wheel_speeds_from_twist(tw, MEASURED), MEASURED)
    assert back.v_mps == pytest.approx(tw.v_mps, rel=1e-12)
    assert back.omega_radps == pytest.approx(tw.omega_radps, rel=1e-12)


def test_keys_change_the_controller() -> None:
    """What identify writes must reach the torque law: radii and friction both move τ."""
    u, tw = Twist(0.2, 0.5), Twist(0.1, 0.2)
    base = computed_torque(u, tw, RobotParams())
    radius = computed_torque(u, tw, RobotParams(wheel_radius_right_m=0.026))
    friction = computed_torque(u, tw, RobotParams(coulomb_left_nm=0.05))
    assert radius.right_nm != base.right_nm and radius.left_nm == base.left_nm
    assert friction.left_nm == pytest.approx(base.left_nm + 0.05, abs=1e-6)
    assert friction.right_nm == base.right_nm


def test_config_keys_default_to_table_1() -> None:
    cfg = load_config()
    assert cfg.robot.radius_right_m == cfg.robot.radius_left_m == cfg.robot.wheel_radius_m
    assert not cfg.robot.has_friction
    over = load_config(overrides=["robot.wheel_radius_left_m=0.03", "robot.coulomb_right_nm=0.1"])
    assert over.robot.radius_left_m == 0.03 and over.robot.coulomb_right_nm == 0.1
    assert dataclasses.replace(over.robot, coulomb_right_nm=0.0).has_friction is False
    assert np.isfinite(over.robot.radius_right_m)
