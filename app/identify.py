"""`wmrtrack identify`: a recording's signals into the fits of control/identify.py.

The recording gives the torques sent and the wheel speeds received (log.csv, one row per
telemetry tick) and the camera's poses (frames.csv: vision's pose of every frame, dated at
its believed exposure). The order of the fits matters:

1. the camera's time shift against the odometry (with the configured geometry: a wrong
   radius scales the heading rate, which the fit's scale absorbs, but moves no peak);
2. the wheel radii and the half axle, on camera poses re-dated by that shift;
3. the shift again, with the measured geometry, and the geometry again;
4. the marker mount, the geometry without the mount's share, the mount again;
5. eq. 9's dynamics and friction, with the measured geometry.

Units: SI throughout; ms only where the command prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmrtrack.app.config import Config, load_config
from wmrtrack.app.errors import UserError
from wmrtrack.app.recording import RecordingError, RecordingReader
from wmrtrack.app.runlog import read_run_log
from wmrtrack.control.identify import (
    DYNAMICS_PARAMETERS,
    MOUNT_PARAMETERS,
    LinearFit,
    ShiftFit,
    WheelGeometry,
    WheelSignals,
    dynamics_regressor,
    fit_time_shift,
    heading_regressor,
    least_squares,
    mount_regressor,
    radius_regressor,
    smoothed_derivative,
)
from wmrtrack.control.model import COULOMB_SMOOTHING_RADPS

# [s] Savitzky–Golay window of the dynamics fit: shorter lets the encoders' quantisation
# into the accelerations (biasing I low), longer mixes the nonlinear columns (Coulomb,
# Coriolis) across the window (biasing friction); measured on the benchmark's plant
SMOOTHING_S = 0.12
STRETCH_FRAMES = 10  # camera frames per stretch of the geometry fit (⅓ s at 30 fps)
MAX_SHIFT_S = 0.5  # [s] searched either side of the configured latency
MIN_TICKS = 400  # 2 s at 200 Hz: less is no identification
MIN_FRAMES = 60
# relative standard error above which a parameter counts as not identified (too little
# excitation); friction is judged in absolute terms, being possibly zero
MAX_RELATIVE_ERROR = {"mass_kg": 0.1, "inertia_kgm2": 0.1, "radius": 0.01, "half_axle": 0.02}
MAX_FRICTION_ERROR_NM = 0.05
MAX_SHIFT_ERROR_S = 0.02
MAX_MOUNT_ERROR = (0.02, 0.01, 0.01)  # [rad, m, m] yaw, forward, left


@dataclass(frozen=True)
class RunSignals:
    """What identification reads of a recording."""

    cfg: Config  # the configuration the run used
    t_s: np.ndarray  # (n,) tick times
    wheel_right_radps: np.ndarray
    wheel_left_radps: np.ndarray
    tau_right_nm: np.ndarray  # sent at t_s, held until the next tick
    tau_left_nm: np.ndarray
    excited: np.ndarray  # (n,) bool: armed and moving (not acquiring, not stopped)
    t_camera_s: np.ndarray  # (k,) believed exposure times of frames with a pose
    x_camera_m: np.ndarray
    y_camera_m: np.ndarray
    heading_camera_rad: np.ndarray


@dataclass(frozen=True)
class Geometry:
    fit_radii: LinearFit
    fit_ratios: LinearFit  # a_i = r_i/(2b) from the heading rows
    geometry: WheelGeometry
    half_axle_stderr_m: float
    residual_m: float
    stretches: int


@dataclass(frozen=True)
class Identified:
    """Everything `identify` found, with the figures it prints and writes."""

    signals: RunSignals
    dynamics: LinearFit
    geometry: Geometry
    shift_before: ShiftFit  # with the configured geometry
    shift: ShiftFit  # with the measured geometry
    configured_latency_s: float
    # for the plots: the dynamics fit's measured and predicted sides [N], per sample
    measured_n: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    predicted_n: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    com_offset_constrained: bool = False
    mount: LinearFit | None = None  # the marker mount's error (yaw, forward, left)

    @property
    def latency_s(self) -> float:
        return self.configured_latency_s + self.shift.shift_s

    def robot_values(self) -> dict[str, tuple[float, float]]:
        """The [robot] keys to write, each (value, standard error)."""
        p, dyn, g = self.signals.cfg.robot, self.dynamics, self.geometry
        m, sm = dyn.value("mass_kg"), dyn.error("mass_kg")
        inertia, si = dyn.value("inertia_kgm2"), dyn.error("inertia_kgm2")
        m_c = m - 2.0 * p.wheel_mass_kg
        b = g.geometry.half_axle_m
        d = dyn.value("mc_d_kgm") / m_c if self.com_offset_constrained else p.com_offset_m
        i_c = inertia - m_c * d**2 - 2.0 * p.wheel_mass_kg * b**2 - 2.0 * p.wheel_inertia_diam_kgm2
        out = {
            "body_mass_kg": (m_c, sm),
            "body_inertia_kgm2": (i_c, si),
            "wheel_radius_right_m": (g.geometry.radius_right_m, g.fit_radii.stderr[0]),
            "wheel_radius_left_m": (g.geometry.radius_left_m, g.fit_radii.stderr[1]),
            "half_axle_m": (b, g.half_axle_stderr_m),
        }
        if self.com_offset_constrained:
            out["com_offset_m"] = (d, dyn.error("mc_d_kgm") / m_c)
        for name in DYNAMICS_PARAMETERS[3:]:
            # a friction figure below zero is noise around none: written as none
            out[name] = (max(0.0, dyn.value(name)), dyn.error(name))
        return {k: (float(v), float(s)) for k, (v, s) in out.items()}


def read_signals(folder: Path) -> RunSignals:
    """The recording's configuration, ticks and camera poses.

    Raises
    ------
    UserError
        Not a recording, no telemetry (no wheel speeds or torques), too few ticks or poses.
    """
    try:
        reader = RecordingReader(folder)
        raw_cfg = reader.config()
    except RecordingError as exc:
        raise UserError(str(exc)) from None
    if raw_cfg is None:
        raise UserError(f"{folder}: no config.json (identify needs the configuration of the run)")
    cfg = load_config(base=raw_cfg, base_name=str(Path(folder) / "config.json"))
    if not reader.has_log:
        raise UserError(f"{folder}: no log.csv: a recording without telemetry cannot be identified")
    try:
        log = read_run_log(reader.log_path)
    except (RecordingError, ValueError) as exc:
        # the reader's errors name the file already ("e2/log.csv: e2/log.csv: empty")
        text = str(exc)
        named = text.startswith(str(reader.log_path))
        raise UserError(text if named else f"{reader.log_path}: {text}") from None
    finite = np.isfinite(log["wheel_r_radps"]) & np.isfinite(log["wheel_l_radps"])
    finite &= np.isfinite(log["tau_r_nm"]) & np.isfinite(log["tau_l_nm"])
    if finite.sum() < MIN_TICKS:
        raise UserError(
            f"{folder}: {int(finite.sum())} ticks with wheel speeds and torques (telemetry); "
            f"identify needs at least {MIN_TICKS}"
        )
    ok = np.nonzero(finite)[0]
    t_cap, x, y, h = _camera_poses(reader)
    if len(t_cap) < MIN_FRAMES:
        raise UserError(f"{folder}: {len(t_cap)} frames with a pose; identify needs {MIN_FRAMES}")
    phase = log["phase"][ok]
    return RunSignals(
        cfg,
        log["t_s"][ok],
        log["wheel_r_radps"][ok],
        log["wheel_l_radps"][ok],
        log["tau_r_nm"][ok],
        log["tau_l_nm"][ok],
        np.isin(phase, ("tracking", "ending")),
        t_cap,
        x,
        y,
        h,
    )


def _camera_poses(reader: RecordingReader) -> tuple[np.ndarray, ...]:
    """frames.csv's measured poses: (t_capture, x, y, heading), frames without one left out."""
    import csv

    t, x, y, h = [], [], [], []
    with open(reader.folder / "frames.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            try:
                vals = [float(row[k]) for k in ("t_capture_s", "x_m", "y_m", "heading_rad")]
            except (KeyError, TypeError, ValueError):
                continue  # no marker in that frame (empty pose), or a torn last row
            if all(math.isfinite(v) for v in vals):
                t.append(vals[0]), x.append(vals[1]), y.append(vals[2]), h.append(vals[3])
    return tuple(np.asarray(a) for a in (t, x, y, h))


def _wheel_angles(s: RunSignals) -> tuple[np.ndarray, np.ndarray]:
    """Each wheel's angle at each tick [rad]: a sample's speed is its turn over the period
    that ends at the sample (the board counts encoder edges over it), so the sum of speed
    times period is the encoder's angle, exact to its counting."""
    dt = np.diff(s.t_s, prepend=s.t_s[0] - np.median(np.diff(s.t_s)))
    return np.cumsum(s.wheel_right_radps * dt), np.cumsum(s.wheel_left_radps * dt)


def _odometry_heading(s: RunSignals, g: WheelGeometry) -> np.ndarray:
    """Eq. 18's heading, integrated: (r_R θ_R − r_L θ_L)/(2b) at each tick [rad]."""
    th_r, th_l = _wheel_angles(s)
    return (g.radius_right_m * th_r - g.radius_left_m * th_l) / (2.0 * g.half_axle_m)


def _shift(s: RunSignals, g: WheelGeometry) -> ShiftFit:
    sel = (s.t_camera_s > s.t_s[s.excited][0]) & (s.t_camera_s < s.t_s[s.excited][-1])
    if sel.sum() < MIN_FRAMES:
        raise UserError(
            f"{sel.sum()} camera poses while excited; the latency needs at least {MIN_FRAMES}"
        )
    return fit_time_shift(
        s.t_camera_s[sel], s.heading_camera_rad[sel], s.t_s, _odometry_heading(s, g), MAX_SHIFT_S
    )


@dataclass(frozen=True)
class Stretches:
    """The run cut into stretches of STRETCH_FRAMES camera frames, for eq. 6's fits: the
    frames at the bounds (``idx``), and the odometry steps cut at those bounds, each with
    its stretch (``segment``), the camera's heading at its middle and each wheel's turn."""

    idx: np.ndarray
    segment: np.ndarray
    heading: np.ndarray
    n: int
    d_r: np.ndarray
    d_l: np.ndarray


def _stretches(s: RunSignals, shift_s: float) -> Stretches:
    t_cam = s.t_camera_s - shift_s  # the frames' true exposure times
    inside = (t_cam > s.t_s[s.excited][0]) & (t_cam < s.t_s[s.excited][-1])
    idx = np.nonzero(inside)[0][::STRETCH_FRAMES]
    if len(idx) < 12:
        raise UserError("too little excitation to identify the wheel radii: too few stretches")
    bounds = t_cam[idx]
    th_r, th_l = _wheel_angles(s)
    # odometry steps cut at the stretch bounds: the angle interpolated there (a wheel's speed
    # is constant over a period, so its angle is linear in between)
    t_all = np.union1d(s.t_s, bounds)
    t_all = t_all[(t_all >= bounds[0]) & (t_all <= bounds[-1])]
    a_r, a_l = np.interp(t_all, s.t_s, th_r), np.interp(t_all, s.t_s, th_l)
    mid = 0.5 * (t_all[1:] + t_all[:-1])
    seg = np.searchsorted(bounds, mid) - 1
    heading = np.interp(mid, t_cam, np.unwrap(s.heading_camera_rad))
    return Stretches(idx, seg, heading, len(bounds) - 1, np.diff(a_r), np.diff(a_l))


def _mount(s: RunSignals, shift_s: float, g: WheelGeometry) -> LinearFit:
    """The marker mount's error (control/identify.py, mount_regressor) with the measured
    geometry: yaw, forward and left offset."""
    st = _stretches(s, shift_s)
    v_dt = 0.5 * (g.radius_right_m * st.d_r + g.radius_left_m * st.d_l)  # eq. 18
    w_dt = 0.5 * (g.radius_right_m * st.d_r - g.radius_left_m * st.d_l) / g.half_axle_m
    phi, base = mount_regressor(v_dt, w_dt, st.heading, st.segment, st.n)
    dp = np.column_stack([np.diff(s.x_camera_m[st.idx]), np.diff(s.y_camera_m[st.idx])])
    return least_squares(phi, dp.reshape(-1) - base, MOUNT_PARAMETERS)


def _geometry(
    s: RunSignals, shift_s: float, start: WheelGeometry, mount: LinearFit | None = None
) -> Geometry:
    """Wheel radii and half axle over stretches of STRETCH_FRAMES frames: the camera's
    heading changes give r_R/(2b) and r_L/(2b), its displacements the scale 2b
    (control/identify.py). ``mount``: a marker-mount error found before, whose share of the
    displacements (the marker circling P_o as the robot turns) is taken out first; ``start``
    the geometry to compute that share with."""
    st = _stretches(s, shift_s)
    idx, seg, heading, n, d_r, d_l = st.idx, st.segment, st.heading, st.n, st.d_r, st.d_l
    # heading rows: a_i = r_i / (2b), the ratio of the three lengths
    dphi = np.diff(np.unwrap(s.heading_camera_rad)[idx])
    ratios = least_squares(heading_regressor(d_r, d_l, seg, n), dphi, ("a_right", "a_left"))
    a = ratios.values
    if not (a[0] > 0 and a[1] > 0):
        raise UserError("too little excitation to identify the wheel geometry (no turning)")
    # displacement rows: their scale 2b (r_i = 2b·a_i)
    phi = radius_regressor(d_r, d_l, heading, seg, n) @ a
    obs = np.column_stack([np.diff(s.x_camera_m[idx]), np.diff(s.y_camera_m[idx])]).reshape(-1)
    if mount is not None:
        g = start
        v_dt = 0.5 * (g.radius_right_m * d_r + g.radius_left_m * d_l)
        w_dt = 0.5 * (g.radius_right_m * d_r - g.radius_left_m * d_l) / g.half_axle_m
        obs = obs - mount_regressor(v_dt, w_dt, heading, seg, n)[0] @ mount.values
    scale = least_squares(phi[:, None], obs, ("two_b",))
    two_b, e_two_b = float(scale.values[0]), float(scale.stderr[0])
    if not two_b > 0:
        raise UserError("too little excitation to identify the wheel geometry (no driving)")
    # errors of a product, the two fits' errors independent (heading vs position noise)
    e_r = np.hypot(a * e_two_b, two_b * ratios.stderr)
    radii = LinearFit(
        ("wheel_radius_right_m", "wheel_radius_left_m"),
        two_b * a,
        e_r,
        scale.residual_rms,
        scale.rows,
    )
    return Geometry(
        radii,
        ratios,
        WheelGeometry(float(two_b * a[0]), float(two_b * a[1]), 0.5 * two_b),
        0.5 * e_two_b,
        scale.residual_rms,
        n,
    )


def _dynamics(s: RunSignals, g: WheelGeometry) -> tuple[LinearFit, np.ndarray, np.ndarray]:
    """Eq. 9 on a uniform grid: wheel angles and torque impulses interpolated onto it, then
    differentiated by one filter (speed, acceleration, torque alike)."""
    dt = float(np.median(np.diff(s.t_s)))
    t0, t1 = s.t_s[s.excited][0], s.t_s[s.excited][-1]
    grid = np.arange(t0, t1, dt)
    window = 2 * round(SMOOTHING_S / dt / 2) + 1
    th_r, th_l = _wheel_angles(s)
    # ∫τ dt at each tick: the torque sent at tick k is on the wheels until tick k+1
    hold = np.diff(s.t_s, append=s.t_s[-1] + dt)
    j_r = np.concatenate([[0.0], np.cumsum(s.tau_right_nm * hold)])[:-1]
    j_l = np.concatenate([[0.0], np.cumsum(s.tau_left_nm * hold)])[:-1]
    ar, al = np.interp(grid, s.t_s, th_r), np.interp(grid, s.t_s, th_l)
    jr, jl = np.interp(grid, s.t_s, j_r), np.interp(grid, s.t_s, j_l)

    # every signal through the same filter: the second derivative, of the wheel angle's
    # integral (speed), of the angle (acceleration) and of the torque's double integral; a
    # first-derivative filter has another gain at the excitation's frequencies than a
    # second-derivative one, which would bias m and I by several per cent
    def integral(x: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * dt)])

    def filtered(x: np.ndarray) -> np.ndarray:
        return smoothed_derivative(integral(integral(x)), dt, window, 2)

    speed_r = smoothed_derivative(integral(ar), dt, window, 2)
    speed_l = smoothed_derivative(integral(al), dt, window, 2)
    w = WheelSignals(
        speed_r,
        speed_l,
        smoothed_derivative(ar, dt, window, 2),
        smoothed_derivative(al, dt, window, 2),
        smoothed_derivative(integral(jr), dt, window, 2),
        smoothed_derivative(integral(jl), dt, window, 2),
        filtered(np.tanh(speed_r / COULOMB_SMOOTHING_RADPS)),
        filtered(np.tanh(speed_l / COULOMB_SMOOTHING_RADPS)),
    )
    keep = slice(window, len(grid) - window)  # the filter's edges are extrapolation
    w = WheelSignals(*(np.asarray(a)[keep] for a in w.__dict__.values()))
    phi, y = dynamics_regressor(w, g, s.cfg.robot.wheel_inertia_axle_kgm2)
    excited_ratio = np.abs(y).max() if len(y) else 0.0
    if excited_ratio == 0.0:
        raise UserError("too little excitation to identify the dynamics: no torque")
    fit = least_squares(phi, y, DYNAMICS_PARAMETERS, rows_per_sample=2, lag=2 * window)
    return fit, y, phi @ fit.values


def _check(ident: Identified) -> None:
    """Refuse figures the run did not constrain, naming the parameter."""
    dyn, g = ident.dynamics, ident.geometry
    for name in ("mass_kg", "inertia_kgm2"):
        v, e = dyn.value(name), dyn.error(name)
        if not (v > 0 and e <= MAX_RELATIVE_ERROR[name] * v):
            raise UserError(
                f"too little excitation to identify {name}: {v:.4g} ± {e:.2g} "
                f"(more than {MAX_RELATIVE_ERROR[name]:.0%}); excite longer or harder"
            )
    for name in DYNAMICS_PARAMETERS[3:]:
        if not dyn.error(name) <= MAX_FRICTION_ERROR_NM:
            raise UserError(
                f"too little excitation to identify {name}: standard error "
                f"{dyn.error(name):.2g} (more than {MAX_FRICTION_ERROR_NM} N·m)"
            )
    for i, name in enumerate(("wheel_radius_right_m", "wheel_radius_left_m")):
        v, e = float(g.fit_radii.values[i]), float(g.fit_radii.stderr[i])
        if not e <= MAX_RELATIVE_ERROR["radius"] * v:
            raise UserError(f"too little excitation to identify {name}: {v:.4g} ± {e:.2g} m")
    b = g.geometry.half_axle_m
    if not g.half_axle_stderr_m <= MAX_RELATIVE_ERROR["half_axle"] * b:
        raise UserError(
            f"too little excitation to identify half_axle_m: {b:.4g} ± {g.half_axle_stderr_m:.2g} m"
        )
    m = ident.mount
    if m is not None:
        for name, limit in zip(MOUNT_PARAMETERS, MAX_MOUNT_ERROR, strict=True):
            if not m.error(name) <= limit:
                key = "marker.yaw_rad" if name.startswith("yaw") else "marker.offset_m"
                raise UserError(
                    f"too little turning to identify {key} ({name}: ± {m.error(name):.2g}); "
                    "the excitation must turn the robot on the spot"
                )
    if not ident.shift.stderr_s <= MAX_SHIFT_ERROR_S:
        raise UserError(
            "too little excitation to identify the camera latency: "
            f"± {ident.shift.stderr_s * 1e3:.0f} ms"
        )


def identify(folder: Path) -> Identified:
    """All fits of one recording (module docstring), checked for excitation."""
    s = read_signals(folder)
    if s.excited.sum() < MIN_TICKS:
        raise UserError(f"{folder}: {int(s.excited.sum())} ticks moving; needs {MIN_TICKS}")
    p = s.cfg.robot
    configured = WheelGeometry(p.radius_right_m, p.radius_left_m, p.half_axle_m)
    try:
        before = _shift(s, configured)
        geo = _geometry(s, before.shift_s, configured)
        after = _shift(s, geo.geometry)
        geo = _geometry(s, after.shift_s, geo.geometry)
        # a mount error moves the camera's P_o as the robot turns, which the scale fit would
        # take for wheel travel: mount, geometry without the mount's share, mount again
        mount = _mount(s, after.shift_s, geo.geometry)
        geo = _geometry(s, after.shift_s, geo.geometry, mount)
        mount = _mount(s, after.shift_s, geo.geometry)
        dyn, measured, predicted = _dynamics(s, geo.geometry)
    except ValueError as exc:
        # the fits' own refusals (control/identify.py: a flat cost in the time shift, fewer
        # rows than parameters; numpy's LinAlgError is one too) on a recording in which the
        # robot did not move or turn: a traceback before
        raise UserError(f"{folder}: too little excitation to identify the robot: {exc}") from None
    mcd, mcd_err = dyn.value("mc_d_kgm"), dyn.error("mc_d_kgm")
    ident = Identified(
        s,
        dyn,
        geo,
        before,
        after,
        s.cfg.camera.latency_s or 0.0,
        measured,
        predicted,
        com_offset_constrained=bool(mcd_err < 0.2 * abs(mcd)),
        mount=mount,
    )
    _check(ident)
    return ident


def marker_values(ident: Identified) -> dict[str, tuple[object, object]]:
    """marker.offset_m and marker.yaw_rad, the configured mount corrected by the fit, with
    standard errors ((forward, left) for the offset)."""
    m, cfg = ident.mount, ident.signals.cfg.marker
    assert m is not None
    off = (
        cfg.offset_m[0] + m.value("offset_error_forward_m"),
        cfg.offset_m[1] + m.value("offset_error_left_m"),
    )
    err = (m.error("offset_error_forward_m"), m.error("offset_error_left_m"))
    return {
        "offset_m": (off, err),
        "yaw_rad": (cfg.yaw_rad + m.value("yaw_error_rad"), m.error("yaw_error_rad")),
    }


def overlay(ident: Identified) -> dict:
    """The config overlay: the measured [robot] keys, the marker mount and
    camera.latency_s, as `--config` takes them (same names as data/default.toml)."""
    robot = {k: v for k, (v, _) in ident.robot_values().items()}
    marker = marker_values(ident)
    return {
        "robot": robot,
        "marker": {
            "offset_m": [float(v) for v in marker["offset_m"][0]],
            "yaw_rad": float(marker["yaw_rad"][0]),
        },
        "camera": {"latency_s": float(ident.latency_s)},
    }
