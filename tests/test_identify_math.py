"""The identification's regressors and fits (control/identify.py), issue 15."""

from __future__ import annotations

import numpy as np
import pytest

from wmrtrack.control.identify import (
    DYNAMICS_PARAMETERS,
    MOUNT_PARAMETERS,
    WheelGeometry,
    WheelSignals,
    dynamics_regressor,
    fit_time_shift,
    heading_regressor,
    least_squares,
    mount_regressor,
    radius_regressor,
)
from wmrtrack.control.laws import forward_dynamics
from wmrtrack.control.model import ReducedDynamics, RobotParams


def _signals(wr, wl, ar, al, tr, tl) -> WheelSignals:
    return WheelSignals(*(np.atleast_1d(np.asarray(x, float)) for x in (wr, wl, ar, al, tr, tl)))


def test_regressor_hand_worked() -> None:
    """r_R = 0.5, r_L = 0.25, b = 2, I_w = 0.1; ω = (2, 2), ω̇ = (4, 4), τ = (1, 0.5):
    v = 0.75, ω = 0.125, v̇ = 1.5, ω̇ = 0.25; pushes (1 − 0.4)/0.5 = 1.2, (0.5 − 0.4)/0.25 = 0.4."""
    phi, y = dynamics_regressor(
        _signals(2.0, 2.0, 4.0, 4.0, 1.0, 0.5), WheelGeometry(0.5, 0.25, 2.0), 0.1
    )
    np.testing.assert_allclose(y, [1.6, 0.8], rtol=1e-12)
    np.testing.assert_allclose(
        phi,
        [
            [1.5, 0.0, -0.015625, 4.0, 8.0, 2.0, 4.0],
            [0.0, 0.125, 0.046875, 4.0, -8.0, 2.0, -4.0],
        ],
        rtol=1e-12,
    )


def test_regressor_is_the_models_dynamics() -> None:
    """Samples made by forward_dynamics (eq. 9 of a robot with unequal wheels and friction)
    fit back to that robot's m, I, m_c d and friction, exactly (no noise)."""
    p = RobotParams(
        body_mass_kg=7.0,
        body_inertia_kgm2=0.3,
        wheel_radius_right_m=0.0255,
        viscous_right_nmsprad=0.004,
        viscous_left_nmsprad=0.006,
        coulomb_right_nm=0.03,
        coulomb_left_nm=0.02,
    )
    dyn = ReducedDynamics.from_params(p)
    rng = np.random.default_rng(1)
    n = 200
    v, om = rng.normal(0, 0.2, n), rng.normal(0, 1.0, n)
    tr, tl = rng.normal(0, 0.3, n), rng.normal(0, 0.3, n)
    acc = np.array(
        [forward_dynamics(a, b, c, d, dyn) for a, b, c, d in zip(tr, tl, v, om, strict=True)]
    )
    rr, rl, b = p.radius_right_m, p.radius_left_m, p.half_axle_m
    w = _signals(
        (v + b * om) / rr,
        (v - b * om) / rl,
        (acc[:, 0] + b * acc[:, 1]) / rr,
        (acc[:, 0] - b * acc[:, 1]) / rl,
        tr,
        tl,
    )
    phi, y = dynamics_regressor(w, WheelGeometry(rr, rl, b), p.wheel_inertia_axle_kgm2)
    fit = least_squares(phi, y, DYNAMICS_PARAMETERS, rows_per_sample=2)
    want = {
        "mass_kg": p.mass_kg,
        "inertia_kgm2": p.inertia_kgm2,
        "mc_d_kgm": p.body_mass_kg * p.com_offset_m,
        "viscous_right_nmsprad": 0.004,
        "viscous_left_nmsprad": 0.006,
        "coulomb_right_nm": 0.03,
        "coulomb_left_nm": 0.02,
    }
    for name, value in want.items():
        assert fit.value(name) == pytest.approx(value, rel=1e-6), name
    assert fit.residual_rms < 1e-9


def test_standard_errors_cover_the_truth() -> None:
    """With noise, the truth lies within 3 standard errors in (nearly) every trial, and the
    errors shrink with the noise: they measure the fit, not decoration."""
    rng = np.random.default_rng(2)
    theta = np.array([2.0, -1.0])
    misses = 0
    for _ in range(50):
        phi = rng.normal(size=(400, 2))
        y = phi @ theta + rng.normal(0, 0.1, 400)
        fit = least_squares(phi, y, ("a", "b"))
        misses += int(np.any(np.abs(fit.values - theta) > 3 * fit.stderr))
        assert 0.002 < fit.stderr[0] < 0.01
    assert misses <= 2


def test_correlated_residuals_widen_the_errors() -> None:
    """Smoothed (correlated) noise: the lag-aware errors are wider than the naive ones."""
    rng = np.random.default_rng(3)
    phi = np.column_stack([np.sin(np.arange(2000) / 30.0), np.ones(2000)])
    noise = np.convolve(rng.normal(0, 0.1, 2040), np.ones(41) / 41, mode="valid")
    y = phi @ np.array([1.0, 0.5]) + noise
    naive = least_squares(phi, y, ("a", "b"))
    robust = least_squares(phi, y, ("a", "b"), lag=80)
    assert robust.stderr[0] > 2.0 * naive.stderr[0]


def test_radius_and_half_axle_regressors() -> None:
    """A robot driving an arc: the displacements give the radii, the heading changes r_i/(2b)."""
    rr, rl, b, dt = 0.0255, 0.025, 0.105, 0.005
    n = 2000
    wr = 4.0 + np.sin(np.arange(n) * dt * 3.0)
    wl = 3.0 - np.cos(np.arange(n) * dt * 2.0)
    v, om = 0.5 * (rr * wr + rl * wl), 0.5 * (rr * wr - rl * wl) / b
    heading = np.concatenate([[0.0], np.cumsum(om * dt)])
    x = np.concatenate([[0.0], np.cumsum(v * np.cos(heading[:-1]) * dt)])
    y = np.concatenate([[0.0], np.cumsum(v * np.sin(heading[:-1]) * dt)])
    seg = np.arange(n) // 100
    k = np.arange(0, n + 1, 100)
    phi = radius_regressor(wr * dt, wl * dt, heading[:-1], seg, 20)
    obs = np.column_stack([np.diff(x[k]), np.diff(y[k])]).reshape(-1)
    fit = least_squares(phi, obs, ("r_R", "r_L"))
    assert fit.values == pytest.approx([rr, rl], rel=1e-9)
    a = least_squares(heading_regressor(wr * dt, wl * dt, seg, 20), np.diff(heading[k]), ("R", "L"))
    assert a.values == pytest.approx([rr / (2 * b), rl / (2 * b)], rel=1e-9)


def test_time_shift_found() -> None:
    """A camera heading that is the odometry's 0.07 s late is found 0.07 s late."""
    t = np.arange(0.0, 20.0, 0.005)
    heading = 0.3 * np.sin(2.1 * t) + 0.2 * np.sin(5.3 * t + 1.0)
    rng = np.random.default_rng(4)
    t_cam = np.arange(0.5, 19.5, 1 / 30)
    true = np.interp(t_cam - 0.07, t, heading)
    fit = fit_time_shift(t_cam, true + rng.normal(0, 0.002, len(t_cam)), t, heading, 0.3)
    assert fit.shift_s == pytest.approx(0.07, abs=3 * fit.stderr_s + 1e-4)
    assert fit.stderr_s < 0.005
    assert fit.scale == pytest.approx(1.0, abs=0.02)


def test_mount_regressor_finds_a_mount_error() -> None:
    """A robot rocking and turning whose marker sits 12 mm ahead and 7 mm left of where the
    config says, turned by 0.02 rad: the stretches give back those three numbers."""
    dt, n = 0.005, 6000
    t = np.arange(n) * dt
    v = 0.1 * np.sin(1.3 * t)
    w = 0.8 * np.sin(2.1 * t + 0.5)
    heading = np.concatenate([[0.3], 0.3 + np.cumsum(w * dt)])
    x = np.concatenate([[0.0], np.cumsum(v * np.cos(heading[:-1]) * dt)])
    y = np.concatenate([[0.0], np.cumsum(v * np.sin(heading[:-1]) * dt)])
    da, dl, dpsi = 0.012, 0.007, 0.02
    xm = x + np.cos(heading) * da - np.sin(heading) * dl  # measured P_o = P_o + R(φ)(Δa, Δl)
    ym = y + np.sin(heading) * da + np.cos(heading) * dl
    hm = heading + dpsi
    seg = np.arange(n) // 60
    k = np.arange(0, n + 1, 60)
    phi, base = mount_regressor(v * dt, w * dt, hm[:-1], seg, n // 60)
    obs = np.column_stack([np.diff(xm[k]), np.diff(ym[k])]).reshape(-1) - base
    fit = least_squares(phi, obs, MOUNT_PARAMETERS)
    assert fit.values == pytest.approx([dpsi, da, dl], rel=0.05, abs=2e-4)
