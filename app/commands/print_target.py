"""`wmrtrack print marker|chessboard|charuco --out FILE.pdf|.svg|.png`: a target at true scale.

The robot's marker (from the config's [marker], with its quiet zone outlined for cutting)
or a calibration board, its sizes and ids printed in the margin next to a 100 mm scale bar:
print at 100 % (no "fit to page") and check the bar with a ruler. PDF and SVG are vector
pages of the target's own size (PDF through matplotlib, already a dependency for the plots);
PNG is rasterised at --dpi.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import numpy as np

from wmrtrack.app.config import RANGES, Range, ranged
from wmrtrack.app.errors import UserError
from wmrtrack.app.outputs import check_output_file, replaced_file
from wmrtrack.calibration.marker_spec import MarkerError
from wmrtrack.calibration.targets import LABEL_MM, PAGE_MARGIN_MM, SCALE_BAR_MM, Target

DPI_RANGE = Range(50, 2400, "dpi")
MM_PER_INCH = 25.4
# the raster is one byte per pixel in memory: a 330 x 267 mm board at 2400 dpi is 0.8 Gpx,
# ~1 GB and 9 s. A 1 m marker at 2400 dpi (10 Gpx) ran for minutes, a 100 x 100 board of
# 10 m squares asked numpy for 8 PiB: refused, with the size, before any work
MAX_RASTER_PX = 1_000_000_000


def register(subparsers: argparse._SubParsersAction) -> None:
    from wmrtrack.app.commands.calibrate import _board_args

    p = subparsers.add_parser(
        "print",
        help="the robot's marker or a calibration board at true scale (PDF, SVG or PNG)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("target", choices=("marker", "chessboard", "charuco"))
    p.add_argument("--out", type=Path, required=True, help="FILE.pdf, FILE.svg or FILE.png")
    p.add_argument("--dpi", type=ranged(DPI_RANGE, int), default=300, help="PNG resolution")
    p.add_argument("--config", type=Path, help="TOML config ([marker] section)")
    p.add_argument("--marker-id", type=ranged(RANGES["marker.marker_id"], int))
    p.add_argument("--marker-size", type=ranged(RANGES["marker.size_m"]))
    _board_args(p, board_required=False)
    p.set_defaults(func=run)


def _target(args: argparse.Namespace) -> Target:
    from wmrtrack.app.commands.calibrate import board_from_args
    from wmrtrack.calibration.targets import board_target, marker_target

    if args.target == "marker":
        from wmrtrack.app.config import load_config

        spec = load_config(args.config).marker
        over = {"marker_id": args.marker_id, "size_m": args.marker_size}
        try:
            spec = dataclasses.replace(spec, **{k: v for k, v in over.items() if v is not None})
        except MarkerError as exc:
            raise UserError(str(exc)) from exc
        return marker_target(spec)
    args.board = args.target
    if args.square is None:
        raise UserError(f"print {args.target} needs --square (side [m])")
    return board_target(board_from_args(args))


def _svg(t: Target) -> str:
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{t.width_mm:.3f}mm" '
        f'height="{t.height_mm:.3f}mm" viewBox="0 0 {t.width_mm:.3f} {t.height_mm:.3f}">',
        f'<rect x="0" y="0" width="{t.width_mm:.3f}" height="{t.height_mm:.3f}" fill="white"/>',
    ]
    for poly in t.polygons:
        pts = " ".join(f"{x:.4f},{y:.4f}" for x, y in poly)
        out.append(f'<polygon points="{pts}" fill="black"/>')
    if t.cut_box_mm is not None:
        x0, y0, x1, y1 = t.cut_box_mm
        out.append(
            f'<rect x="{x0:.4f}" y="{y0:.4f}" width="{x1 - x0:.4f}" height="{y1 - y0:.4f}" '
            'fill="none" stroke="#999" stroke-width="0.2" stroke-dasharray="2,2"/>'
        )
    y = t.height_mm - PAGE_MARGIN_MM - LABEL_MM + 4
    out.append(
        f'<rect x="{PAGE_MARGIN_MM}" y="{y:.3f}" width="{SCALE_BAR_MM}" height="1" fill="black"/>'
    )
    out.append(
        f'<text x="{PAGE_MARGIN_MM}" y="{y + 6:.3f}" font-family="sans-serif" font-size="3.5">'
        f"{t.label}; bar = {SCALE_BAR_MM:g} mm, print at 100 %</text>"
    )
    out.append("</svg>")
    return "\n".join(out) + "\n"


PT_PER_MM = 72.0 / MM_PER_INCH
LABEL_FONT_MM = 3.5  # as the SVG's font-size


def _pdf(t: Target, file: Path) -> None:
    """One page of exactly the target's size, the polygons filled in page millimetres."""
    from matplotlib.backends.backend_pdf import FigureCanvasPdf
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon, Rectangle

    fig = Figure(figsize=(t.width_mm / MM_PER_INCH, t.height_mm / MM_PER_INCH))
    FigureCanvasPdf(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    ax.set_xlim(0.0, t.width_mm)
    ax.set_ylim(t.height_mm, 0.0)  # y down, as the Target's page coordinates
    for poly in t.polygons:
        # no outline: a stroke would widen every black square by its line width
        ax.add_patch(Polygon(poly, closed=True, facecolor="black", edgecolor="none", lw=0))
    if t.cut_box_mm is not None:
        x0, y0, x1, y1 = t.cut_box_mm
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                fill=False,
                edgecolor="#999999",
                lw=0.2 * PT_PER_MM,
                linestyle=(0, (10, 10)),  # in line widths: 2 mm dashes, as the SVG's
            )
        )
    y = t.height_mm - PAGE_MARGIN_MM - LABEL_MM + 4
    ax.add_patch(Rectangle((PAGE_MARGIN_MM, y), SCALE_BAR_MM, 1.0, facecolor="black", lw=0))
    ax.text(
        PAGE_MARGIN_MM,
        y + 6,
        f"{t.label}; bar = {SCALE_BAR_MM:g} mm, print at 100 %",
        fontsize=LABEL_FONT_MM * PT_PER_MM,
        family="sans-serif",
        va="baseline",
    )
    fig.savefig(file, format="pdf", metadata={"Title": t.label, "Creator": "wmrtrack print"})


def raster_size(t: Target, dpi: int) -> tuple[int, int]:
    """(width, height) [px] of the target rasterised at ``dpi``."""
    px_per_mm = dpi / MM_PER_INCH
    return round(t.width_mm * px_per_mm), round(t.height_mm * px_per_mm)


def rasterise(t: Target, dpi: int) -> np.ndarray:
    """The target as a grey image at ``dpi`` (anti-aliased edges)."""
    px_per_mm = dpi / MM_PER_INCH
    w, h = raster_size(t, dpi)
    img = np.full((h, w), 255, np.uint8)
    shift = 4  # 1/16 px vertices; a pixel's centre is at (i + 0.5) on the page
    scale = px_per_mm * (1 << shift)
    polys = [np.round(p * scale - 0.5 * (1 << shift)).astype(np.int32) for p in t.polygons]
    cv2.fillPoly(img, polys, 0, cv2.LINE_AA, shift)
    y = round((t.height_mm - PAGE_MARGIN_MM - LABEL_MM + 4) * px_per_mm)
    x0 = round(PAGE_MARGIN_MM * px_per_mm)
    cv2.rectangle(img, (x0, y), (x0 + round(SCALE_BAR_MM * px_per_mm), y + round(px_per_mm)), 0, -1)
    cv2.putText(
        img,
        f"{t.label}; bar = {SCALE_BAR_MM:g} mm, print at 100 %",
        (x0, y + round(6 * px_per_mm)),
        cv2.FONT_HERSHEY_SIMPLEX,
        px_per_mm * 0.12,
        0,
        max(1, round(px_per_mm * 0.25)),
        cv2.LINE_AA,
    )
    return img


def run(args: argparse.Namespace) -> int:
    suffix = args.out.suffix.lower()
    if suffix not in (".pdf", ".svg", ".png"):
        raise UserError(f"--out {args.out}: must end in .pdf, .svg or .png")
    check_output_file("--out", args.out, [(args.config, "the --config file")])
    target = _target(args)
    if suffix == ".png":
        w, h = raster_size(target, args.dpi)
        if w * h > MAX_RASTER_PX:
            raise UserError(
                f"--out {args.out}: {target.width_mm:.0f} x {target.height_mm:.0f} mm at "
                f"--dpi {args.dpi} is {w} x {h} px, more than {MAX_RASTER_PX:.0e} px; "
                "lower --dpi or write .svg"
            )
    try:
        with replaced_file(args.out) as tmp:
            if suffix == ".svg":
                tmp.write_text(_svg(target), encoding="utf-8")
            elif suffix == ".pdf":
                _pdf(target, tmp)
            elif not cv2.imwrite(str(tmp), rasterise(target, args.dpi)):
                raise OSError("cannot encode the image")
    except (OSError, cv2.error) as exc:
        raise UserError(
            f"--out {args.out}: cannot write: {getattr(exc, 'strerror', None) or exc}"
        ) from None
    print(f"wrote {args.out} ({target.width_mm:.0f} x {target.height_mm:.0f} mm): {target.label}")
    return 0
