"""Figures of one run that compare tracking laws fairly: each scored on the point it tracks.

The paper's law, paper-exact and Stanley keep P (d ahead of the axle) on the path; Kanayama's
law and regulated pure pursuit keep the axle midpoint on it (control/controllers.py). On an
arc the two points cannot both be on the tape (asin(d/R) of heading between them), so a law
judged on the other's point looks 10-30 mm off. Used by `wmrtrack sweep` (its rows) and
benchmarks/bench_controllers.py (its table and the peers' tuning).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wmrtrack.app.summary import (
    settle_judged_until,
    settle_time,
    time_reaching,
    torque_chatter,
    true_error_columns,
)
from wmrtrack.control.path import ReferencePath

TRACKS_AXLE = frozenset({"kanayama", "rpp"})
FOLLOWERS = frozenset({"rpp", "stanley"})  # follow the path without the moving R
END_MM = 5.0  # [mm] the tracked point this near the path end has arrived


def tracked_point(controller: str) -> str:
    return "axle" if controller in TRACKS_AXLE else "P"


def controller_figures(
    cols: dict[str, np.ndarray], path: ReferencePath, controller: str, d_m: float, speed_mps: float
) -> dict[str, Any]:
    """Settle, cross-track RMS / max of the tracked point, of P and of the axle after settle
    (from the first curvature change when it never settles), timing at the path end, peak
    torque and chatter; true pose against the true path (a sim's log).

    Settle is app/summary.py's judgement (|e1|, |e2| < 2 mm, |e3| < 1° held up to the first
    curvature change, or to where the followed reference starts turning if that is earlier:
    settle_judged_until, so that a vision run's settle is its summary.json's) at the tracked
    point, on cross-track alone for the laws without a moving reference point (FOLLOWERS).
    """
    t = cols["t_s"] - cols["t_s"][0]
    x, y, h = cols["true_x_m"], cols["true_y_m"], cols["true_heading_rad"]
    px, py = x + d_m * np.cos(h), y + d_m * np.sin(h)
    cross_p = path.distance_to(px, py) * 1e3
    cross_o = path.distance_to(x, y) * 1e3
    axle = controller in TRACKS_AXLE
    tracked = cross_o if axle else cross_p
    tx, ty = (x, y) if axle else (px, py)
    end = path.at(path.length_m)
    near_end = np.nonzero(np.hypot(tx - end.x_m, ty - end.y_m) * 1e3 < END_MM)[0]
    t_end = float(t[near_end[0]]) if len(near_end) else None
    changes = path.curvature_changes_m()
    rel = {**cols, "t_s": t}
    t_change = time_reaching(rel, float(changes[0])) if len(changes) else t[-1]
    until = settle_judged_until(rel, path, t_change)
    if controller in FOLLOWERS:
        z = np.zeros(len(t))
        settle = settle_time(t, z, np.where(np.isfinite(tracked), tracked, 1e9) / 1e3, z, until)
    else:
        e1, e2, e3 = true_error_columns(cols, 0.0 if axle else d_m)
        settle = settle_time(t, e1, e2, e3, until)
    active = np.isin(cols["phase"], ("tracking", "ending"))
    after = active & (t >= (settle if settle is not None else t_change))
    tau = np.maximum(np.abs(cols["tau_r_nm"]), np.abs(cols["tau_l_nm"]))
    ch = [torque_chatter(t, cols[c], after) for c in ("tau_r_nm", "tau_l_nm")]

    def rms(a: np.ndarray) -> float | None:
        return round(float(np.sqrt(np.mean(a[after] ** 2))), 4) if np.any(after) else None

    def mx(a: np.ndarray) -> float | None:
        return round(float(np.max(a[after])), 4) if np.any(after) else None

    return {
        "settle_s": None if settle is None else round(settle, 3),
        "tracked_point": tracked_point(controller),
        "tracked_rms_mm": rms(tracked),
        "tracked_max_mm": mx(tracked),
        "p_rms_mm": rms(cross_p),
        "p_max_mm": mx(cross_p),
        "axle_rms_mm": rms(cross_o),
        "axle_max_mm": mx(cross_o),
        "timing_s": None if t_end is None else round(t_end - path.length_m / speed_mps, 3),
        "tau_peak_nm": round(float(np.max(tau)), 4),
        "tau_peak_after_settle_nm": round(float(np.max(tau[after])), 4) if np.any(after) else None,
        "chatter_nm": round(float(np.sqrt(np.mean(np.square(ch)))), 5)
        if all(c is not None for c in ch)
        else None,
    }
