"""Identification of the robot's model from a run: the regressors and the fits, pure math.

Three fits, each of one part of the paper's model (Lam & Dat) against measured signals:

- **Dynamics** (eq. 9): M̄ v̇ + V̄ v + F̄ = B̄ τ is linear in the total mass m = m_c + 2 m_w,
  the yaw inertia I about the axle and m_c·d (the only combinations of Table 1 that torques
  and wheel speeds can tell apart), and in each wheel's viscous and Coulomb friction. The
  wheel inertia I_w and the geometry (r_R, r_L, b) are held known. :func:`dynamics_regressor`
  writes eq. 9 as y = Φ θ, :func:`least_squares` fits θ with standard errors.
- **Odometry geometry** (eq. 6 with eq. 18): the camera's displacement over a stretch of
  time is linear in the two wheel radii (:func:`radius_regressor`), its heading change in
  r_R/(2b) and r_L/(2b) (:func:`heading_regressor`).
- **Camera latency**: the time shift δ that best lines up the camera's heading increments
  with the odometry's (:func:`fit_time_shift`), nonlinear in δ: a grid, then a parabola.

Accelerations come from filtered wheel angles (:func:`smoothed_derivative`), and the torque
through the same filter, so that both sides of eq. 9 see the same smoothing.

Standard errors: residuals of filtered signals are correlated over the filter's window, so
the textbook σ²(ΦᵀΦ)⁻¹ would claim several times too much precision; :func:`least_squares`
uses the Newey–West (Bartlett-weighted) covariance over ``lag`` samples instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from wmrtrack.control.model import COULOMB_SMOOTHING_RADPS

PARABOLA_HALF_WIDTH_S = 0.015  # [s] of the latency fit's cost around its minimum

DYNAMICS_PARAMETERS = (
    "mass_kg",  # m = m_c + 2 m_w                        [kg]
    "inertia_kgm2",  # I = m_c d² + 2 m_w b² + I_c + 2 I_m  [kg·m²] about P_o
    "mc_d_kgm",  # m_c·d                                  [kg·m]
    "viscous_right_nmsprad",  # [N·m/(rad/s)] at the wheel
    "viscous_left_nmsprad",
    "coulomb_right_nm",  # [N·m] at the wheel
    "coulomb_left_nm",
)


@dataclass(frozen=True)
class WheelGeometry:
    """Each wheel's radius and the half axle [m] (eq. 18)."""

    radius_right_m: float
    radius_left_m: float
    half_axle_m: float


@dataclass(frozen=True)
class WheelSignals:
    """Uniformly sampled wheel signals, shape (n,) each: speed [rad/s], acceleration
    [rad/s²] and drive torque [N·m] per wheel, all through the same smoothing filter.

    ``sign_*``: sign(ω_i) for the Coulomb columns, through that filter too (the filter of a
    sign is not the sign of the filtered speed near a reversal); None: the smoothed sign of
    the speed given."""

    speed_right_radps: np.ndarray
    speed_left_radps: np.ndarray
    accel_right_radps2: np.ndarray
    accel_left_radps2: np.ndarray
    torque_right_nm: np.ndarray
    torque_left_nm: np.ndarray
    sign_right: np.ndarray | None = None
    sign_left: np.ndarray | None = None


@dataclass(frozen=True)
class LinearFit:
    """θ of y ≈ Φ θ with standard errors; ``residual_rms`` in the unit of y."""

    names: tuple[str, ...]
    values: np.ndarray  # (p,)
    stderr: np.ndarray  # (p,)
    residual_rms: float
    rows: int

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def error(self, name: str) -> float:
        return float(self.stderr[self.names.index(name)])


def smoothed_derivative(x: np.ndarray, dt_s: float, window: int, deriv: int) -> np.ndarray:
    """The ``deriv``-th derivative of uniformly sampled ``x`` by a Savitzky–Golay filter
    (cubic, ``window`` samples, odd): a local polynomial fit, so a signal that is smooth over
    the window passes undistorted while the encoders' one-count steps are averaged away."""
    return savgol_filter(x, window, 3, deriv=deriv, delta=dt_s, mode="interp")


def dynamics_regressor(
    w: WheelSignals, geometry: WheelGeometry, wheel_inertia_axle_kgm2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 9, M̄ v̇ + V̄ v + F̄ = B̄ τ, rearranged to be linear in :data:`DYNAMICS_PARAMETERS`.

    With ω_i, ω̇_i the wheel speeds and accelerations, v = (r_R ω_R + r_L ω_L)/2 and
    ω = (r_R ω_R − r_L ω_L)/(2b) (eq. 18), and the wheel inertia's share moved to the known
    side, the force row and the yaw-moment row (divided by b, so that both rows are forces
    [N] and weigh alike) are

    .. math:: \\frac{τ_R - I_w \\dot ω_R}{r_R} + \\frac{τ_L - I_w \\dot ω_L}{r_L}
              = m \\dot v - (m_c d) ω^2 + \\frac{τ_{f,R}}{r_R} + \\frac{τ_{f,L}}{r_L}

              \\frac{τ_R - I_w \\dot ω_R}{r_R} - \\frac{τ_L - I_w \\dot ω_L}{r_L}
              = \\frac{I \\dot ω + (m_c d) ω v}{b} + \\frac{τ_{f,R}}{r_R} - \\frac{τ_{f,L}}{r_L}

    with τ_f,i = c_v,i ω_i + c_c,i sign(ω_i) (the smoothed sign of control/model.py).

    Returns
    -------
    phi : (2n, 7) array, rows alternating force, moment/b per sample
    y : (2n,) array [N]
    """
    rr, rl, b = geometry.radius_right_m, geometry.radius_left_m, geometry.half_axle_m
    iw = wheel_inertia_axle_kgm2
    wr, wl = w.speed_right_radps, w.speed_left_radps
    v = 0.5 * (rr * wr + rl * wl)
    om = 0.5 * (rr * wr - rl * wl) / b
    v_dot = 0.5 * (rr * w.accel_right_radps2 + rl * w.accel_left_radps2)
    om_dot = 0.5 * (rr * w.accel_right_radps2 - rl * w.accel_left_radps2) / b
    fr = (w.torque_right_nm - iw * w.accel_right_radps2) / rr  # net push of each wheel [N]
    fl = (w.torque_left_nm - iw * w.accel_left_radps2) / rl
    sr = np.tanh(wr / COULOMB_SMOOTHING_RADPS) if w.sign_right is None else w.sign_right
    sl = np.tanh(wl / COULOMB_SMOOTHING_RADPS) if w.sign_left is None else w.sign_left
    zero = np.zeros_like(wr)
    force = np.column_stack([v_dot, zero, -(om**2), wr / rr, wl / rl, sr / rr, sl / rl])
    moment = np.column_stack([zero, om_dot / b, om * v / b, wr / rr, -wl / rl, sr / rr, -sl / rl])
    n = len(wr)
    phi = np.empty((2 * n, len(DYNAMICS_PARAMETERS)))
    phi[0::2], phi[1::2] = force, moment
    y = np.empty(2 * n)
    y[0::2], y[1::2] = fr + fl, fr - fl
    return phi, y


def least_squares(
    phi: np.ndarray,
    y: np.ndarray,
    names: tuple[str, ...],
    rows_per_sample: int = 1,
    lag: int = 0,
) -> LinearFit:
    """Ordinary least squares θ = argmin |y − Φθ|² with Newey–West standard errors.

    The covariance is A⁻¹ S A⁻¹, A = ΦᵀΦ, S = Σ_l (1 − |l|/(lag+1)) Σ_t g_t g_{t−l}ᵀ with
    g_t the score (φ e summed over the ``rows_per_sample`` rows of sample t); ``lag`` = 0 is
    the heteroscedasticity-robust form. Columns are scaled to unit norm for the solve, so
    parameters of very different size do not lose digits.

    Raises
    ------
    ValueError
        Fewer rows than parameters.
    """
    n_rows, p = phi.shape
    if n_rows <= p:
        raise ValueError(f"{n_rows} rows cannot fit {p} parameters")
    scale = np.linalg.norm(phi, axis=0)
    scale[scale == 0.0] = 1.0
    a = phi / scale
    theta_s, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = y - a @ theta_s
    cov = newey_west_covariance(a, resid, rows_per_sample, lag)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None)) / scale
    return LinearFit(
        tuple(names),
        theta_s / scale,
        stderr,
        float(np.sqrt(np.mean(resid**2))),
        n_rows,
    )


def newey_west_covariance(
    jac: np.ndarray, resid: np.ndarray, rows_per_sample: int = 1, lag: int = 0
) -> np.ndarray:
    """Covariance of a least-squares estimate with Jacobian ``jac`` (rows × p) and
    residuals ``resid``, robust to residuals correlated over ``lag`` samples:
    A⁻¹ S A⁻¹, A = JᵀJ, S = Σ_l (1 − |l|/(lag+1)) Σ_t g_t g_{t−l}ᵀ, g_t = Σ_rows J e."""
    n_rows, p = jac.shape
    ata_inv = np.linalg.pinv(jac.T @ jac)
    g = (jac * resid[:, None]).reshape(-1, rows_per_sample, p).sum(axis=1)
    s = g.T @ g
    for lag_i in range(1, min(lag, len(g) - 1) + 1):
        c = g[lag_i:].T @ g[:-lag_i]
        s += (1.0 - lag_i / (lag + 1.0)) * (c + c.T)
    return ata_inv @ s @ ata_inv * (n_rows / max(1, n_rows - p))  # small-sample correction


def radius_regressor(
    dtheta_right_rad: np.ndarray,
    dtheta_left_rad: np.ndarray,
    heading_rad: np.ndarray,
    segment: np.ndarray,
    n_segments: int,
) -> np.ndarray:
    """Eq. 6 with eq. 18 summed over stretches of time, linear in (r_R, r_L).

    Over one odometry step a wheel turning by Δθ_i carries the axle midpoint by r_i Δθ_i / 2
    along the heading φ, so a stretch's displacement is

    .. math:: Δx = r_R \\sum \\tfrac12 Δθ_R \\cos φ + r_L \\sum \\tfrac12 Δθ_L \\cos φ

    (and Δy with sin φ). ``segment`` gives each step's stretch (0 … n_segments − 1, −1:
    none). Returns the (2·n_segments, 2) regressor, rows alternating x, y per stretch.
    """
    keep = segment >= 0
    idx, c, s = segment[keep], np.cos(heading_rad[keep]), np.sin(heading_rad[keep])
    half_r, half_l = 0.5 * dtheta_right_rad[keep], 0.5 * dtheta_left_rad[keep]
    phi = np.zeros((n_segments, 2, 2))
    np.add.at(phi[:, 0, 0], idx, half_r * c)
    np.add.at(phi[:, 0, 1], idx, half_l * c)
    np.add.at(phi[:, 1, 0], idx, half_r * s)
    np.add.at(phi[:, 1, 1], idx, half_l * s)
    return phi.reshape(2 * n_segments, 2)


def heading_regressor(
    dtheta_right_rad: np.ndarray,
    dtheta_left_rad: np.ndarray,
    segment: np.ndarray,
    n_segments: int,
) -> np.ndarray:
    """Eq. 18's ω = (r_R ω_R − r_L ω_L)/(2b) summed over each stretch:

    .. math:: Δφ = a_R \\sum Δθ_R - a_L \\sum Δθ_L,\\quad a_i = r_i / (2b)

    linear in (a_R, a_L). The camera's heading is far more precise than its position, so
    these rows fix the ratio r_R : r_L : b, and the displacements (:func:`radius_regressor`)
    only the common scale 2b. Returns the (n_segments, 2) regressor.
    """
    keep = segment >= 0
    phi = np.zeros((n_segments, 2))
    np.add.at(phi[:, 0], segment[keep], dtheta_right_rad[keep])
    np.add.at(phi[:, 1], segment[keep], -dtheta_left_rad[keep])
    return phi


MOUNT_PARAMETERS = ("yaw_error_rad", "offset_error_forward_m", "offset_error_left_m")


def mount_regressor(
    v_dt_m: np.ndarray,
    w_dt_rad: np.ndarray,
    heading_rad: np.ndarray,
    segment: np.ndarray,
    n_segments: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The marker mount's error, linear in (Δψ, Δa, Δl), from eq. 6 over stretches.

    Vision turns the marker's pose into the robot's with the configured mount (offset (a, l)
    from P_o, yaw ψ). If the true mount is off by (Δa, Δl, Δψ), the measured heading is
    φ + Δψ and the measured P_o is the true one plus R(φ)(Δa, Δl). Over a stretch, with
    e = (cos φ, sin φ), e⊥ = (−sin φ, cos φ) at the measured heading and v dt, ω dt from
    the wheels (eq. 18):

    .. math:: Δp_{cam} - \\sum v\\,dt\\,e = -Δψ \\sum v\\,dt\\,e_⊥
              + Δa \\sum ω\\,dt\\,e_⊥ - Δl \\sum ω\\,dt\\,e

    (small Δψ): a yaw error shows as sideways driving, an offset error as the marker
    circling P_o when the robot turns on the spot. Returns (Φ (2n, 3), base (2n,)) with the
    rows alternating x, y per stretch and base = Σ v dt e, to subtract from Δp_cam.
    """
    keep = segment >= 0
    idx = segment[keep]
    c, s_ = np.cos(heading_rad[keep]), np.sin(heading_rad[keep])
    v, w = v_dt_m[keep], w_dt_rad[keep]
    phi = np.zeros((n_segments, 2, 3))
    base = np.zeros((n_segments, 2))
    np.add.at(base[:, 0], idx, v * c)
    np.add.at(base[:, 1], idx, v * s_)
    np.add.at(phi[:, 0, 0], idx, v * s_)  # −Δψ Σ v e⊥: e⊥ = (−s, c)
    np.add.at(phi[:, 1, 0], idx, -v * c)
    np.add.at(phi[:, 0, 1], idx, -w * s_)  # Δa Σ ω e⊥
    np.add.at(phi[:, 1, 1], idx, w * c)
    np.add.at(phi[:, 0, 2], idx, -w * c)  # −Δl Σ ω e
    np.add.at(phi[:, 1, 2], idx, -w * s_)
    return phi.reshape(2 * n_segments, 3), base.reshape(2 * n_segments)


@dataclass(frozen=True)
class ShiftFit:
    """The camera's time shift against the odometry: camera time − shift_s = odometry time."""

    shift_s: float
    stderr_s: float
    scale: float  # camera heading rate / odometry heading rate (≈ 1 with the right b)
    residual_rad: float  # RMS of the per-frame heading increments' misfit
    frames: int


def fit_time_shift(
    t_camera_s: np.ndarray,
    heading_camera_rad: np.ndarray,
    t_odometry_s: np.ndarray,
    heading_odometry_rad: np.ndarray,
    max_shift_s: float,
    lag: int = 30,
) -> ShiftFit:
    """The shift δ and scale k that best line up the camera's heading increments with the
    odometry's: min Σ_k [Δφ_cam,k − k (Φ(t_k+1 − δ) − Φ(t_k − δ))]², Φ the odometry heading
    interpolated linearly, k solved for each δ. Heading *increments* (rates), so that
    neither a constant heading offset nor odometry drift matters.

    The cost in δ is a broad bowl with a ripple of a few milliseconds on it (the encoders'
    counts and the 200 Hz ticks beating against the 30 Hz frames); a local optimiser stops
    in a ripple's dip, off by up to 5 ms. So: a grid over ±``max_shift_s`` finds the bowl, and
    a parabola fitted to the cost over ±PARABOLA_HALF_WIDTH_S around it gives δ (its
    vertex) and the standard error (its curvature, A = JᵀJ, times the residual variance),
    widened by the Newey–West factor over ``lag`` frames (vision's heading errors follow the
    robot's slow motion and are not white).
    """
    d_cam = np.diff(np.unwrap(heading_camera_rad))

    def profile(shift: float) -> tuple[float, float, np.ndarray, np.ndarray]:
        x = np.diff(np.interp(t_camera_s - shift, t_odometry_s, heading_odometry_rad))
        k = float(x @ d_cam / (x @ x)) if x @ x > 0 else 0.0
        r = d_cam - k * x
        return float(r @ r), k, r, x

    grid = np.arange(-max_shift_s, max_shift_s + 1e-12, 0.002)
    best = float(grid[int(np.argmin([profile(g)[0] for g in grid]))])
    near = best + np.arange(-PARABOLA_HALF_WIDTH_S, PARABOLA_HALF_WIDTH_S + 1e-12, 0.0005)
    cost = np.array([profile(g)[0] for g in near])
    a, b, _ = np.polyfit(near - best, cost, 2)
    if not a > 0:
        raise ValueError("the heading increments do not determine a time shift")
    shift = best - b / (2.0 * a)
    c_min, k, r, x = profile(shift)
    n = len(r)
    sigma2 = c_min / max(1, n - 2)
    var = sigma2 / a  # cost ≈ C_min + A (δ − δ*)², A = JᵀJ of the shift
    # Newey–West widening: the robust over the plain variance of the same fit, at δ*
    h = 1e-4
    jac = -k * (profile(shift + h)[3] - profile(shift - h)[3]) / (2.0 * h)
    jac = np.column_stack([jac, x])
    plain = np.linalg.pinv(jac.T @ jac)[0, 0] * sigma2
    robust = newey_west_covariance(jac, r, 1, lag)[0, 0]
    var *= max(1.0, robust / plain) if plain > 0 else 1.0
    return ShiftFit(shift, float(math.sqrt(var)), k, float(math.sqrt(c_min / n)), n)
