"""Accuracy of the closed loop on the paper scenario (camera none: the controller reads the
true pose), under the variations the control-core issue asks about.

Deterministic (seeded), so the table is the same on every machine; the baseline row is the
paper's idealised continuous setting.

    python benchmarks/bench_control.py
"""

from __future__ import annotations

import math

import numpy as np

from wmrtrack.app.config import load_config
from wmrtrack.app.runlog import records_to_columns
from wmrtrack.app.sim.loop import CONTINUOUS, run_sim
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.app.summary import control_summary, true_error_columns

CASES = [
    ("continuous 1 kHz (baseline)", list(CONTINUOUS)),
    ("two-rate 30 Hz / 200 Hz", []),
    ("mass & inertia -20%", ["sim.mass_factor=0.8", "sim.inertia_factor=0.8"]),
    ("mass & inertia +20%", ["sim.mass_factor=1.2", "sim.inertia_factor=1.2"]),
    ("1 frame latency", ["sim.camera_latency_s=0.0333333"]),
    ("2 frames latency", ["sim.camera_latency_s=0.0666667"]),
    (
        "pose noise 0.5 mm / 0.2 deg",
        ["sim.pose_noise_m=0.0005", f"sim.heading_noise_rad={math.radians(0.2)}"],
    ),
]


def main() -> None:
    scenario = load_scenario("paper")
    d = 0.08
    print("closed loop, paper scenario, camera none; errors of P against the true path")
    print(
        f"{'case':30} {'settle s':>8} {'arc e3°':>8} {'CT rms mm':>9} {'CT max mm':>9} "
        f"{'v dev %':>7} {'max dVo (0.2-5 s)':>17} {'stop':>9}"
    )
    for label, overrides in CASES:
        cfg = load_config(overrides=overrides)
        res = run_sim(cfg, scenario)
        cols = records_to_columns(res.records)
        s = control_summary(cols, scenario.path, cfg.reference, d)
        e1, e2, e3 = true_error_columns(cols, d)
        v_o = 0.5 * e1**2 + 0.5 * e2**2 + (1 - np.cos(e3)) / cfg.gains.k2
        t = cols["t_s"]
        straight = (t >= 0.2) & (t < 5.0)
        print(
            f"{label:30} {s['settle_s']:8.3f} {s['e3_steady_on_arc_deg']:8.2f} "
            f"{s['cross_track_rms_mm']:9.3f} {s['cross_track_max_mm']:9.3f} "
            f"{100 * s['v_max_dev_from_vr_after_settle']:7.2f} "
            f"{np.max(np.diff(v_o[straight])):17.2e} {res.stop_reason:>9}"
        )
    print(f"asin(d/R) = {math.degrees(math.asin(d / 0.27)):.2f} deg (the arc's exact e3)")


if __name__ == "__main__":
    main()
