"""Figures of merit of a run, computed from its log columns (summary.json)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wmrtrack.app.runlog import robot_track
from wmrtrack.control.laws import tracking_errors
from wmrtrack.control.path import ReferencePath
from wmrtrack.control.reference import SpeedProfile
from wmrtrack.control.types import Pose, ReferenceState

SETTLE_E1_M = 2e-3
SETTLE_E2_M = 2e-3
SETTLE_E3_RAD = math.radians(1.0)
ARC_WARMUP_S = 2.0
# The reference counts as turning where its curvature ω_r/v_r has moved off the start's by
# this fraction of the first joint's step (a quarter: a measured path's curvature noise, up
# to 0.48 m⁻¹ on the paper scenario, stays below it), or, on a path without joints (a
# measured one), by TURN_START_1PM (R = 2 m). An ω_r threshold counted that noise as a turn
# from the first tick at 0.3 m/s, where no vision run could then settle.
TURN_START_FRACTION = 0.25
TURN_START_1PM = 0.5
CHATTER_WINDOW_S = 0.2  # [s] torque chatter: deviation from the moving mean over this


LATENCY_STAGES = ("exposure_to_grab", "grab_to_pose", "pose_to_command")


def latency_summary(stages: dict[str, list[float]]) -> dict[str, Any]:
    """``latency_ms`` of summary.json: p50 and p99 [ms] of each stage of a frame's way —
    exposure → frame grabbed → pose → the first torque command computed with it — and of
    their sum over the frames that went all the way."""
    out: dict[str, Any] = {}
    for name in LATENCY_STAGES:
        out[name] = _percentiles(stages.get(name, []))
    n = min(len(stages.get(k, [])) for k in LATENCY_STAGES)
    total = [sum(stages[k][i] for k in LATENCY_STAGES) for i in range(n)]
    out["total"] = _percentiles(total)
    return out


def _percentiles(values_s: list[float]) -> dict[str, float | None]:
    v = np.asarray([x for x in values_s if math.isfinite(x)], dtype=float) * 1e3
    if not len(v):
        return {"p50": None, "p99": None}
    return {
        "p50": round(float(np.percentile(v, 50)), 3),
        "p99": round(float(np.percentile(v, 99)), 3),
    }


def torque_chatter(t: np.ndarray, tau: np.ndarray, sel: np.ndarray) -> float | None:
    """RMS deviation [N·m] of ``tau`` from its centred ``CHATTER_WINDOW_S`` moving mean over
    the samples ``sel``: what is left once the torque the motion needs is taken out."""
    if np.count_nonzero(sel) < 3 or len(t) < 3:
        return None
    dt = float(np.median(np.diff(t)))
    n = max(3, round(CHATTER_WINDOW_S / dt) | 1)  # odd: centred
    if len(tau) < n:
        return None
    mean = np.convolve(tau, np.ones(n) / n, mode="same")
    half = n // 2
    inner = np.zeros(len(tau), dtype=bool)
    inner[half : len(tau) - half] = True  # where the window is whole
    dev = (tau - mean)[sel & inner]
    return float(np.sqrt(np.mean(dev * dev))) if len(dev) else None


def true_error_columns(
    cols: dict[str, np.ndarray], d_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e1–e3 (eq. 19) of the true pose against the reference logged at the same tick."""
    n = len(cols["t_s"])
    out = np.full((3, n), np.nan)
    for i in range(n):
        x, y, h = cols["true_x_m"][i], cols["true_y_m"][i], cols["true_heading_rad"][i]
        if not math.isfinite(x):
            continue
        ref = ReferenceState(
            cols["xr_m"][i], cols["yr_m"][i], cols["heading_r_rad"][i], cols["v_r_mps"][i], 0.0
        )
        e = tracking_errors(Pose(x, y, h), ref, d_m)
        out[:, i] = (e.e1_m, e.e2_m, e.e3_rad)
    return out[0], out[1], out[2]


def settle_time(
    t: np.ndarray, e1: np.ndarray, e2: np.ndarray, e3: np.ndarray, until_s: float
) -> float | None:
    """First time after which |e1| < 2 mm, |e2| < 2 mm and |e3| < 1° hold up to ``until_s``."""
    window = t <= until_s
    ok = (np.abs(e1) < SETTLE_E1_M) & (np.abs(e2) < SETTLE_E2_M) & (np.abs(e3) < SETTLE_E3_RAD)
    ok = ok[window]
    tw = t[window]
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return float(tw[0] if len(bad) == 0 else tw[bad[-1] + 1])


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else None


def _max_abs(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if len(x) else None


def _scaled(v: float | None, k: float) -> float | None:
    return None if v is None else round(v * k, 6)


def settle_judged_until(
    cols: dict[str, np.ndarray], path: ReferencePath, t_joint_s: float
) -> float:
    """Until when settling is judged: ``path``'s first curvature change (reached at
    ``t_joint_s``), or earlier where the reference the controller followed starts to turn
    (a measured path's curvature step is smoothed, so it turns before the tape does)."""
    changes = path.curvature_changes_m()
    before, threshold = 0.0, TURN_START_1PM
    if len(changes):
        before = path.at(float(changes[0]) - 1e-6).curvature_1pm
        threshold = TURN_START_FRACTION * abs(
            path.at(float(changes[0]) + 1e-6).curvature_1pm - before
        )
    v_r = cols["v_r_mps"]
    turning = np.nonzero(np.abs(cols["omega_r_radps"] - before * v_r) > threshold * np.abs(v_r))[0]
    return min(t_joint_s, float(cols["t_s"][turning[0]])) if len(turning) else t_joint_s


def time_reaching(cols: dict[str, np.ndarray], s_m: float) -> float:
    """When the logged reference point first reached arc length ``s_m`` (the log's clock:
    simulated, wall or replayed; the end of the log if it never did)."""
    reached = np.nonzero(cols["s_m"] >= s_m - 1e-9)[0]
    return float(cols["t_s"][reached[0]] if len(reached) else cols["t_s"][-1])


def control_summary(
    cols: dict[str, np.ndarray], path: ReferencePath, profile: SpeedProfile, d_m: float
) -> dict[str, Any]:
    """The control figures of summary.json (scored on the true pose where the log has it).

    A log without a single tick (a run stopped before any telemetry arrived) has no figures:
    every one is null.
    """
    if not len(cols["t_s"]):
        return _no_figures(path, d_m)
    # times from the first tick: the log's clock may be simulated, wall or replayed
    cols = {**cols, "t_s": cols["t_s"] - cols["t_s"][0]}
    t = cols["t_s"]
    _, _, _, px, py, has_truth = robot_track(cols, d_m)
    if has_truth:
        e1, e2, e3 = true_error_columns(cols, d_m)
    else:
        e1, e2, e3 = cols["e1_m"], cols["e2_m"], cols["e3_rad"]
    changes = path.curvature_changes_m()
    t_joint = time_reaching(cols, float(changes[0])) if len(changes) else t[-1]
    settle = settle_time(t, e1, e2, e3, settle_judged_until(cols, path, t_joint))
    after = t >= (settle if settle is not None else np.inf)
    moving = cols["phase"] == "tracking"
    # steady heading error on the first arc: from 2 s after entering it to leaving it (or braking)
    e3_arc = None
    if len(changes):
        t_arc0 = t_joint + ARC_WARMUP_S
        t_arc1 = time_reaching(cols, float(changes[1])) if len(changes) > 1 else t[-1]
        brake = path.length_m - profile.speed_mps**2 / (2 * profile.decel_mps2)
        t_arc1 = min(t_arc1, time_reaching(cols, brake))
        sel = (t >= t_arc0) & (t <= t_arc1)
        if np.any(sel):
            e3_arc = float(np.degrees(np.mean(e3[sel])))
    cross = np.full(len(t), np.nan)
    sel = after & np.isfinite(px)
    if np.any(sel):
        cross[sel] = path.distance_to(px[sel], py[sel])
    cruise = after & moving & (cols["v_r_mps"] >= profile.speed_mps - 1e-9)
    v_dev = (
        float(np.max(np.abs(cols["v_mps"][cruise] - profile.speed_mps)) / profile.speed_mps)
        if np.any(cruise)
        else None
    )
    tau = np.maximum(np.abs(cols["tau_r_nm"]), np.abs(cols["tau_l_nm"]))
    steady = after & moving
    chatter = [torque_chatter(t, cols[c], steady) for c in ("tau_r_nm", "tau_l_nm")]
    chatter_rms = (
        float(np.sqrt(np.mean(np.square(chatter)))) if all(c is not None for c in chatter) else None
    )
    return {
        "scored_on": "true pose" if has_truth else "measured pose",
        "settle_s": None if settle is None else round(settle, 4),
        "errors_after_settle": {
            "e1_rms_mm": _scaled(_rms(e1[after]), 1e3),
            "e2_rms_mm": _scaled(_rms(e2[after]), 1e3),
            "e3_rms_deg": _scaled(_rms(e3[after]), 180 / math.pi),
            "e1_max_mm": _scaled(_max_abs(e1[after]), 1e3),
            "e2_max_mm": _scaled(_max_abs(e2[after]), 1e3),
            "e3_max_deg": _scaled(_max_abs(e3[after]), 180 / math.pi),
        },
        "e3_steady_on_arc_deg": None if e3_arc is None else round(e3_arc, 4),
        "e3_expected_on_arc_deg": _expected_arc_e3(path, d_m),
        "cross_track_rms_mm": _scaled(_rms(cross), 1e3),
        "cross_track_max_mm": _scaled(_max_abs(cross), 1e3),
        "v_max_mps": _scaled(_max_abs(cols["v_mps"]), 1.0),
        "omega_max_radps": _scaled(_max_abs(cols["omega_radps"]), 1.0),
        "tau_max_nm": _scaled(_max_abs(tau), 1.0),
        "tau_max_after_settle_nm": _scaled(_max_abs(tau[steady]), 1.0),
        "torque_chatter_nm_rms": _scaled(chatter_rms, 1.0),
        "v_max_dev_from_vr_after_settle": None if v_dev is None else round(v_dev, 5),
    }


def _no_figures(path: ReferencePath, d_m: float) -> dict[str, Any]:
    """control_summary's keys for a run that logged nothing: null where there is no data."""
    return {
        "scored_on": None,
        "settle_s": None,
        "errors_after_settle": dict.fromkeys(
            ("e1_rms_mm", "e2_rms_mm", "e3_rms_deg", "e1_max_mm", "e2_max_mm", "e3_max_deg")
        ),
        "e3_steady_on_arc_deg": None,
        "e3_expected_on_arc_deg": _expected_arc_e3(path, d_m),  # of the path, not the run
        "cross_track_rms_mm": None,
        "cross_track_max_mm": None,
        "v_max_mps": None,
        "omega_max_radps": None,
        "tau_max_nm": None,
        "tau_max_after_settle_nm": None,
        "torque_chatter_nm_rms": None,
        "v_max_dev_from_vr_after_settle": None,
    }


def _expected_arc_e3(path: ReferencePath, d_m: float) -> float | None:
    """asin(d/R) for the first arc: the heading error at which P rides the arc exactly."""
    changes = path.curvature_changes_m()
    if not len(changes):
        return None
    k = path.at(float(changes[0]) + 1e-3).curvature_1pm
    if k == 0 or abs(d_m * k) >= 1:
        return None
    return round(math.degrees(math.asin(d_m * abs(k))), 4)
