"""`wmrtrack identify RECORDING`: the robot's parameters and the camera's latency, measured
from a recorded run (best an excitation run, `wmrtrack run --excite --record DIR`).

Prints each parameter with its standard error and each fit's residual, writes a config
overlay (`--out`, loadable with `--config`) and plots beside it.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import tomli_w

from wmrtrack.app.config import load_config
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import OutputFolder, replaced_file

if TYPE_CHECKING:
    from wmrtrack.app.identify import Identified

HEADER = "# wmrtrack identify: measured from "
UNITS = {  # printed unit and factor from SI
    "body_mass_kg": ("kg", 1.0),
    "body_inertia_kgm2": ("kg·m²", 1.0),
    "com_offset_m": ("mm", 1e3),
    "wheel_radius_right_m": ("mm", 1e3),
    "wheel_radius_left_m": ("mm", 1e3),
    "half_axle_m": ("mm", 1e3),
    "viscous_right_nmsprad": ("mN·m·s/rad", 1e3),
    "viscous_left_nmsprad": ("mN·m·s/rad", 1e3),
    "coulomb_right_nm": ("mN·m", 1e3),
    "coulomb_left_nm": ("mN·m", 1e3),
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify", help="measure the robot's parameters and camera latency from a recording"
    )
    p.add_argument("recording", type=Path, metavar="RECORDING", help="a --record folder")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("out/identify/params.toml"),
        help="config overlay to write (for --config); plots go beside it, in <name>-plots/",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _check_out(out: Path, recording: Path) -> None:
    if out.exists():
        if not out.is_file():
            raise UserError(f"--out {out}: not a file")
        with open(out, encoding="utf-8", errors="replace") as fh:
            if not fh.readline().startswith(HEADER):
                raise UserError(f"--out {out}: exists and is no earlier identify output; refused")
    if out.resolve().is_relative_to(recording.resolve()):
        raise UserError(f"--out {out}: inside the recording; write it elsewhere")


def report(ident: Identified) -> str:
    s, dyn, g = ident.signals, ident.dynamics, ident.geometry
    lines = [
        f"recording: {len(s.t_s)} ticks ({int(s.excited.sum())} excited), "
        f"{len(s.t_camera_s)} camera poses",
        f"dynamics, eq. 9 ({dyn.rows // 2} samples; residual {dyn.residual_rms:.3f} N RMS):",
        f"  {'mass m = m_c + 2 m_w':28s} {dyn.value('mass_kg'):10.4f} ± "
        f"{dyn.error('mass_kg'):.4f} kg",
        f"  {'yaw inertia I about P_o':28s} {dyn.value('inertia_kgm2'):10.5f} ± "
        f"{dyn.error('inertia_kgm2'):.5f} kg·m²",
        f"  {'m_c·d':28s} {dyn.value('mc_d_kgm'):10.4f} ± {dyn.error('mc_d_kgm'):.4f} kg·m"
        + ("" if ident.com_offset_constrained else "  (not constrained: com_offset_m kept)"),
        f"odometry geometry, eq. 6/18 ({g.stretches} stretches; residual "
        f"{g.residual_m * 1e3:.2f} mm RMS per stretch, {g.fit_ratios.residual_rms * 1e3:.2f} mrad)",
        f"camera latency: {ident.latency_s * 1e3:.1f} ± {ident.shift.stderr_s * 1e3:.1f} ms "
        f"(configured {ident.configured_latency_s * 1e3:.1f} + shift "
        f"{ident.shift.shift_s * 1e3:+.1f}; {ident.shift.frames} frames, residual "
        f"{ident.shift.residual_rad * 1e3:.2f} mrad per frame)",
        "written [robot] keys:",
    ]
    for key, (v, e) in ident.robot_values().items():
        unit, k = UNITS[key]
        lines.append(f"  {key:28s} {v * k:10.4f} ± {e * k:.4f} {unit}")
    from wmrtrack.app.identify import marker_values

    marker = marker_values(ident)
    (fw, left), (efw, eleft) = marker["offset_m"]
    yaw, eyaw = marker["yaw_rad"]
    assert ident.mount is not None
    lines += [
        f"  {'marker.offset_m':28s} ({fw * 1e3:.2f} ± {efw * 1e3:.2f}, "
        f"{left * 1e3:.2f} ± {eleft * 1e3:.2f}) mm  (mount fit residual "
        f"{ident.mount.residual_rms * 1e3:.2f} mm)",
        f"  {'marker.yaw_rad':28s} {yaw * 1e3:10.2f} ± {eyaw * 1e3:.2f} mrad",
        f"  {'camera.latency_s':28s} {ident.latency_s * 1e3:10.1f} ± "
        f"{ident.shift.stderr_s * 1e3:.1f} ms",
    ]
    return "\n".join(lines)


def write_overlay(ident: Identified, out: Path, recording: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    from wmrtrack.app.identify import overlay

    text = f"{HEADER}{recording}\n# load with: --config {out}\n" + tomli_w.dumps(overlay(ident))
    # a temporary sibling of its own (an OUT.tmp of the user's was overwritten, and left
    # behind when the overlay did not load)
    with replaced_file(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
        load_config(tmp)  # what --config will read: it must load (keys, ranges)


def write_plots(ident: Identified, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wmrtrack.app.identify import _odometry_heading
    from wmrtrack.control.identify import WheelGeometry

    folder.mkdir(parents=True, exist_ok=True)
    files = []
    n = min(len(ident.measured_n) // 2, 2000)  # the first 10 s at 200 Hz
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, row, label in ((axes[0], 0, "force row [N]"), (axes[1], 1, "moment row / b [N]")):
        ax.plot(ident.measured_n[row : 2 * n : 2], lw=1.0, label="measured (B̄τ − wheel inertia)")
        ax.plot(ident.predicted_n[row : 2 * n : 2], lw=1.0, label="predicted (fitted eq. 9)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[1].set_xlabel("sample (200 Hz)")
    axes[0].set_title("Eq. 9 from the wheel accelerations: measured vs fitted")
    fig.tight_layout()
    files.append(folder / "dynamics_fit.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    s, p = ident.signals, ident.signals.cfg.robot
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    tc = s.t_camera_s
    mid = 0.5 * (tc[1:] + tc[:-1])
    rate_cam = np.diff(np.unwrap(s.heading_camera_rad)) / np.diff(tc)
    sel = (mid > mid[0]) & (mid < mid[0] + 10.0)
    for ax, geo, shift, title in (
        (
            axes[0],
            WheelGeometry(p.radius_right_m, p.radius_left_m, p.half_axle_m),
            0.0,
            "before: configured latency and geometry",
        ),
        (
            axes[1],
            ident.geometry.geometry,
            ident.shift.shift_s,
            f"after: shift {ident.shift.shift_s * 1e3:+.1f} ms, measured geometry",
        ),
    ):
        phi = np.interp(tc - shift, s.t_s, _odometry_heading(s, geo))
        ax.plot(mid[sel], rate_cam[sel], lw=1.0, label="camera")
        ax.plot(mid[sel], (np.diff(phi) / np.diff(tc))[sel], lw=1.0, label="odometry")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("heading rate [rad/s]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[1].set_xlabel("camera time [s]")
    fig.tight_layout()
    files.append(folder / "latency_alignment.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


def run(args: argparse.Namespace) -> int:
    if not args.recording.is_dir():
        raise UserError(f"{args.recording}: not a recording folder")
    _check_out(args.out, args.recording)
    plots_dir = args.out.with_name(args.out.stem + "-plots")
    with contextlib.ExitStack() as stack:
        # the plots folder is an output folder like sim's --out: refused before the fit when
        # it holds files of someone else's, replaced whole (no plots of an earlier run left)
        folder = None
        if not args.no_plots:
            inputs = [(args.recording, "the recording"), (args.out, "the --out overlay")]
            folder = stack.enter_context(OutputFolder(plots_dir, "identify", inputs=inputs))
        # here, not at the top: the fits pull in scipy.signal (0.6 s), which every other
        # command would pay at start-up to build the parser
        from wmrtrack.app.identify import identify

        ident = identify(args.recording)
        files = [] if folder is None else write_plots(ident, folder.path)
        write_overlay(ident, args.out, args.recording)
    plots = [] if folder is None else [folder.shown_path(f) for f in files]
    if not args.quiet:
        print(report(ident))
        print("wrote " + ", ".join(str(p) for p in [args.out, *plots]))
    return 0
