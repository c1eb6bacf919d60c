"""`wmrtrack identify` on a plant that differs from the controller's model (issue 15).

The plant (tests/data/plant-issue15.toml): total mass −25 %, yaw inertia +30 %, viscous and
Coulomb friction at each wheel, the right wheel's radius +2 %, a camera latency of 4 frames
(the controller assumes Table 1 and 2 frames). For each seed: `wmrtrack sim --plant …
--excite --record` through the synthetic camera and vision (30 s, 0.3 N·m), then
`identify` on the recording. Then the paper scenario on that plant, with Table 1's model
(the baseline, same run) and with the identified one (`--config` the overlay).

    python benchmarks/bench_identify.py              # seeds 0 and 1, 30 s (~4 min)
    python benchmarks/bench_identify.py --seconds 15 # shorter excitation

Tables:
1. each recovered figure against the plant's value and the issue's bound, per seed; the
   two seeds' agreement |a − b| / 3·√(σa² + σb²) (≤ 1 passes); the marker mount's bounds
   (1 mm, 5 mrad) are this benchmark's, the issue sets none;
2. the paper scenario: settle time, cross-track RMS / max and torque RMS from 4 s on (the
   true point P against the true path), Table 1's model vs identified.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from wmrtrack.app.cli import main as wmrtrack
from wmrtrack.app.commands.identify import write_overlay
from wmrtrack.app.config import load_config
from wmrtrack.app.identify import Identified, identify, marker_values
from wmrtrack.app.runlog import read_run_log, robot_track
from wmrtrack.app.sim.plant_file import load_plant
from wmrtrack.app.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "tests" / "data" / "plant-issue15.toml"
SEEDS = (0, 1)
SCENARIO = load_scenario("paper")
SCORED_FROM_S = 4.0  # [s] the paper scenario settles in ≈ 3.8 s with the right model


def _quiet(argv: list[str]) -> int:
    """`wmrtrack argv` in this process, its output swallowed; its error shown if it fails
    (a safety stop, exit 5, is a result here, not a failure)."""
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = wmrtrack(argv)
    if code not in (0, 5):
        print(f"wmrtrack {' '.join(argv[:1])}: exit {code}: {err.getvalue().strip()}")
    return code


def _figures(ident: Identified) -> dict[str, tuple[float, float]]:
    """(value, standard error) of each figure the issue bounds, in SI."""
    d, g = ident.dynamics, ident.geometry
    out = {
        "m [kg]": (d.value("mass_kg"), d.error("mass_kg")),
        "I [kg·m²]": (d.value("inertia_kgm2"), d.error("inertia_kgm2")),
        "r_R [m]": (g.geometry.radius_right_m, float(g.fit_radii.stderr[0])),
        "r_L [m]": (g.geometry.radius_left_m, float(g.fit_radii.stderr[1])),
        "b [m]": (g.geometry.half_axle_m, g.half_axle_stderr_m),
    }
    for name in DYN_FRICTION:
        out[name] = (d.value(name), d.error(name))
    out["latency [s]"] = (ident.latency_s, ident.shift.stderr_s)
    marker = marker_values(ident)
    (fw, left), (efw, eleft) = marker["offset_m"]
    out["marker fwd [m]"] = (fw, efw)
    out["marker left [m]"] = (left, eleft)
    out["marker yaw [rad]"] = marker["yaw_rad"]
    return out


DYN_FRICTION = (
    "viscous_right_nmsprad",
    "viscous_left_nmsprad",
    "coulomb_right_nm",
    "coulomb_left_nm",
)


def _targets() -> dict[str, tuple[float, str, float]]:
    """(true value, bound kind, bound) per figure."""
    truth = load_plant(PLANT, load_config())
    p = truth.robot
    out = {
        "m [kg]": (p.mass_kg, "rel", 0.03),
        "I [kg·m²]": (p.inertia_kgm2, "rel", 0.03),
        "r_R [m]": (p.radius_right_m, "rel", 0.003),
        "r_L [m]": (p.radius_left_m, "rel", 0.003),
        "b [m]": (p.half_axle_m, "rel", 0.005),
    }
    for name in DYN_FRICTION:
        out[name] = (getattr(p, name), "rel", 0.10)
    out["latency [s]"] = (truth.camera_latency_s, "abs", 0.005)
    # the issue sets no bound on the mount: 1 mm and 5 mrad, as the fast test checks
    m = truth.marker
    assert m is not None
    out["marker fwd [m]"] = (m.offset_m[0], "abs", 0.001)
    out["marker left [m]"] = (m.offset_m[1], "abs", 0.001)
    out["marker yaw [rad]"] = (m.yaw_rad, "abs", 0.005)
    return out


def _scenario(work: Path, name: str, config: Path | None) -> dict:
    out = work / name
    argv = ["sim", "--plant", str(PLANT), "--out", str(out), "--no-plots", "--quiet"]
    if config is not None:
        argv += ["--config", str(config)]
    code = _quiet(argv)
    if not (out / "summary.json").exists():
        raise SystemExit(f"the paper scenario ({name}) wrote no summary")
    summary = json.loads((out / "summary.json").read_text())
    cols = read_run_log(out / "log.csv")
    # cross-track of the true P from the true path from SCORED_FROM_S on (the summary's is
    # after settling only, and a model that never settles would have none)
    _, _, _, px, py, _ = robot_track(cols, load_config().robot.point_offset_m)
    t = cols["t_s"] - cols["t_s"][0]
    sel = (cols["phase"] == "tracking") & (t >= SCORED_FROM_S) & np.isfinite(px)
    cross = SCENARIO.path.distance_to(px[sel], py[sel])
    tau = np.concatenate([cols["tau_r_nm"][sel], cols["tau_l_nm"][sel]])
    return {
        "exit": code,
        "settle_s": summary.get("settle_s"),
        "cross_track_rms_mm": float(np.sqrt(np.mean(cross**2))) * 1e3,
        "cross_track_max_mm": float(np.max(np.abs(cross))) * 1e3,
        "torque_rms_nm": float(np.sqrt(np.mean(tau**2))),
        "torque_mean_abs_nm": float(np.mean(np.abs(tau))),
        "stop": summary.get("stop_reason"),
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0, help="excitation length [s]")
    args = ap.parse_args(argv)
    targets = _targets()
    results: dict[int, dict[str, tuple[float, float]]] = {}
    walls: dict[int, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        overlay = None
        for seed in SEEDS:
            rec = work / f"rec{seed}"
            t0 = time.perf_counter()
            code = _quiet(
                ["sim", "--plant", str(PLANT), "--excite", "--excite-seconds", str(args.seconds),
                 "--seed", str(seed), "--record", str(rec), "--out", str(work / f"sim{seed}"),
                 "--no-plots", "--quiet"]
            )  # fmt: skip
            if code != 0:
                print(f"excitation run, seed {seed}: exit {code}")
                return 1
            t1 = time.perf_counter()
            ident = identify(rec)
            walls[seed] = (t1 - t0, time.perf_counter() - t1)
            results[seed] = _figures(ident)
            if overlay is None:
                overlay = work / "params.toml"
                write_overlay(ident, overlay, rec)
        table1 = _scenario(work, "table1", None)
        identified = _scenario(work, "identified", overlay)

    a, b = SEEDS
    print(f"identify on {PLANT.name}: excitation {args.seconds:g} s, 0.3 N·m, synthetic camera")
    for seed in SEEDS:
        print(f"  seed {seed}: excitation run {walls[seed][0]:.1f} s wall, identify "
              f"{walls[seed][1]:.1f} s")  # fmt: skip
    head = (f"{'figure':22s} {'plant':>10s} {'seed ' + str(a):>20s} {'err':>8s} "
            f"{'seed ' + str(b):>20s} {'err':>8s} {'bound':>7s} {'seeds/3σ':>8s}")  # fmt: skip
    print(head)
    print("-" * len(head))
    ok = True
    for name, (true, kind, bound) in targets.items():
        row = f"{name:22s} {true:10.5g}"
        for seed in SEEDS:
            v, e = results[seed][name]
            err = v - true
            if kind == "abs":
                unit = name.split("[")[1].rstrip("]")
                shown = f"{err * 1e3:+.2f} m{unit}"
            else:
                shown = f"{100 * err / true:+.2f} %"
            passed = abs(err) <= bound if kind == "abs" else abs(err) <= bound * abs(true)
            ok &= passed
            row += f" {v:11.5g} ± {e:6.2g} {shown:>9s}{'' if passed else '!'}"
        if kind == "abs":
            bound_txt = f"{bound * 1e3:g} m{name.split('[')[1].rstrip(']')}"
        else:
            bound_txt = f"{100 * bound:g} %"
        (va, ea), (vb, eb) = results[a][name], results[b][name]
        agree = abs(va - vb) / (3.0 * math.hypot(ea, eb))
        ok &= agree <= 1.0
        print(f"{row} {bound_txt:>7s} {agree:8.2f}")
    print()
    print("paper scenario on that plant: Table 1's model (baseline) vs identified (seed 0)")
    print(f"{'figure':22s} {'Table 1':>10s} {'identified':>11s} {'ratio':>7s}")
    keys = ("settle_s", "cross_track_rms_mm", "cross_track_max_mm", "torque_rms_nm")
    for key in (*keys, "torque_mean_abs_nm"):
        x, y = table1[key], identified[key]
        ratio = f"{y / x:7.3f}" if x and y is not None else "      —"
        xs = "—" if x is None else f"{x:.4g}"
        ys = "—" if y is None else f"{y:.4g}"
        print(f"{key:22s} {xs:>10s} {ys:>11s} {ratio}")
    print(f"{'stop':22s} {table1['stop']:>10s} {identified['stop']:>11s}")
    print("\nall bounds met" if ok else "\nSOME BOUND MISSED (marked !)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
