"""PNG plots of a run, in the paper's figure order and display units (Figs. 4–9).

Colours from app/palette.py, the same as the rerun viewer's: R, P and the paths look alike
in fig9_xy.png and the floor view, and each series has its viewer colour.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt
import numpy as np

from wmrtrack.app import palette
from wmrtrack.app.palette import mpl
from wmrtrack.app.runlog import robot_track
from wmrtrack.control.path import ReferencePath

RAD2DEG = 180.0 / np.pi


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _series(out: Path, name: str, t: np.ndarray, title: str, ylabel: str, curves: list) -> Path:
    """``curves``: (values, label, palette colour[, line style]) each."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for y, label, colour, *style in curves:
        ax.plot(t, y, *style, label=label, lw=1.2, color=mpl(colour))
    ax.set_title(title)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if len(curves) > 1:
        ax.legend(loc="best")
    return _save(fig, out / name)


def write_plots(
    cols: dict[str, np.ndarray], path: ReferencePath, out_dir: Path, d_m: float
) -> list[Path]:
    """Write fig4_errors … fig9_xy into ``out_dir`` (created) and return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = cols["t_s"]
    files = [
        _series(
            out,
            "fig4_errors.png",
            t,
            "Tracking errors (Fig. 4)",
            "e1, e2 [mm] / e3 [deg]",
            [
                (cols["e1_m"] * 1e3, "e1 [mm]", palette.E1),
                (cols["e2_m"] * 1e3, "e2 [mm]", palette.E2),
                (cols["e3_rad"] * RAD2DEG, "e3 [deg]", palette.E3),
            ],
        ),
        _series(
            out,
            "fig5_wheel_speeds.png",
            t,
            "Wheel angular velocities (Fig. 5)",
            "ω [rad/s]",
            [
                (cols["wheel_r_radps"], "right wheel", palette.RIGHT),
                (cols["wheel_l_radps"], "left wheel", palette.LEFT),
            ],
        ),
        _series(
            out,
            "fig6_linear_velocity.png",
            t,
            "Linear velocity of the centre (Fig. 6)",
            "v [mm/s]",
            [
                (cols["v_mps"] * 1e3, "v", palette.MEASURED),
                (cols["v_p_mps"] * 1e3, "v_p (command)", palette.COMMAND, "--"),
            ],
        ),
        _series(
            out,
            "fig7_angular_velocity.png",
            t,
            "Angular velocity (Fig. 7)",
            "ω [rad/s]",
            [
                (cols["omega_radps"], "ω", palette.MEASURED),
                (cols["omega_p_radps"], "ω_p (command)", palette.COMMAND, "--"),
            ],
        ),
        _series(
            out,
            "fig8_torques.png",
            t,
            "Applied torques (Fig. 8)",
            "τ [N·m]",
            [
                (cols["tau_r_nm"], "right wheel", palette.RIGHT),
                (cols["tau_l_nm"], "left wheel", palette.LEFT),
            ],
        ),
    ]
    fig, ax = plt.subplots(figsize=(6, 6))
    pts = path.points_m
    ref = mpl(palette.PATH_REFERENCE)
    ax.plot(pts[:, 0] * 1e3, pts[:, 1] * 1e3, "--", color=ref, lw=1, label="reference path")
    x, y, _, xp, yp, _ = robot_track(cols, d_m)
    ax.plot(x * 1e3, y * 1e3, lw=1.2, color=mpl(palette.TRACK), label="axle centre P_o")
    ax.plot(xp * 1e3, yp * 1e3, lw=1.2, color=mpl(palette.TRACKING_P), label="tracking point P")
    r_colour = mpl(palette.REFERENCE_R)
    ax.plot(
        cols["xr_m"] * 1e3, cols["yr_m"] * 1e3, ":", color=r_colour, lw=1, label="reference point R"
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title("Robot tracking the reference path (Fig. 9)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    files.append(_save(fig, out / "fig9_xy.png"))
    return files
