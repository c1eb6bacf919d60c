"""`wmrtrack print`: targets read back at true scale (rasterised at a known dpi, detected)."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.commands.print_target import rasterise
from wmrtrack.calibration.boards import CharucoSpec, ChessboardSpec, detect_board
from wmrtrack.calibration.targets import Target

DPI = 150  # a 30 mm square is 177 px: plenty, and detection stays quick
PX_PER_MM = DPI / 25.4


def _square_mm(image: np.ndarray, board) -> float:
    det = detect_board(image, board)
    assert det is not None, "board not found in its own print"
    # every pair of corners: image distance against board distance, least squares
    d_img = np.linalg.norm(det.image_points_px[:, None] - det.image_points_px[None], axis=2)
    d_obj = np.linalg.norm(det.object_points_m[:, None] - det.object_points_m[None], axis=2)
    scale = np.sum(d_img * d_obj) / np.sum(d_obj * d_obj)  # px per m
    return board.square_m * scale / PX_PER_MM


def _svg_target(text: str) -> Target:
    """The SVG's own numbers back (its size in mm, its polygons), to rasterise them."""
    w, h = (float(v) for v in re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', text).groups())
    polys = [
        np.array([[float(v) for v in p.split(",")] for p in pts.split()])
        for pts in re.findall(r'<polygon points="([^"]+)"', text)
    ]
    assert f'width="{w:.3f}mm"' in text
    return Target(polys, w, h, "")


def _pdf_raster(file, board) -> np.ndarray:
    """The PDF's one page rasterised by PDFium at DPI; the page is the target's size."""
    import pypdfium2 as pdfium

    from wmrtrack.calibration.targets import board_target

    pdf = pdfium.PdfDocument(str(file))
    assert len(pdf) == 1
    page = pdf[0]
    want = board_target(board)
    w_pt, h_pt = page.get_size()
    assert w_pt == pytest.approx(want.width_mm * 72 / 25.4, abs=0.01)
    assert h_pt == pytest.approx(want.height_mm * 72 / 25.4, abs=0.01)
    return page.render(scale=DPI / 72, grayscale=True).to_numpy()


BOARDS = {
    "chessboard": (ChessboardSpec(9, 6, 0.03), ["--cols", "9", "--rows", "6", "--square", "0.03"]),
    "charuco": (
        CharucoSpec(5, 4, 0.04, 0.03, "DICT_4X4_50"),
        [
            "--squares-x",
            "5",
            "--squares-y",
            "4",
            "--square",
            "0.04",
            "--marker",
            "0.03",
            "--dict",
            "DICT_4X4_50",
        ],
    ),
}


@pytest.mark.parametrize("kind", list(BOARDS))
@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_printed_board_reads_back_at_true_scale(tmp_path, kind, fmt):
    board, argv = BOARDS[kind]
    out = tmp_path / f"board.{fmt}"
    assert main(["print", kind, *argv, "--dpi", str(DPI), "--out", str(out)]) == 0
    if fmt == "png":
        image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    elif fmt == "pdf":
        image = _pdf_raster(out, board)
    else:
        image = rasterise(_svg_target(out.read_text()), DPI)
    got = _square_mm(image, board)
    want = board.square_m * 1e3
    print(f"\n[print {kind} {fmt}] square {got:.4f} mm (asked {want:g})")
    assert abs(got / want - 1) < 1e-3


@pytest.mark.parametrize("fmt", ["png", "pdf"])
def test_marker_print_is_detected(tmp_path, fmt):
    out = tmp_path / f"marker.{fmt}"
    assert main(["print", "marker", "--marker-id", "3", "--dpi", str(DPI), "--out", str(out)]) == 0
    if fmt == "png":
        image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    else:
        import pypdfium2 as pdfium

        image = pdfium.PdfDocument(str(out))[0].render(scale=DPI / 72, grayscale=True).to_numpy()
    aruco = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = aruco.detectMarkers(image)
    assert ids is not None and ids.ravel().tolist() == [3]
    side_px = np.mean(
        np.linalg.norm(np.diff(corners[0][0], axis=0, append=corners[0][0][:1]), axis=1)
    )
    assert abs(side_px / PX_PER_MM / 80.0 - 1) < 5e-3  # ArUco's corners are pixel-coarse


def test_bad_output_name_is_one_line(tmp_path, capsys):
    assert main(["print", "marker", "--out", str(tmp_path / "m.txt")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and ".svg or .png" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["marker", "--marker-size", "1", "--dpi", "2400"],  # 10 Gpx: ran for minutes
        # a 1 km board: numpy was asked for 8 PiB (a traceback)
        ["chessboard", "--cols", "100", "--rows", "100", "--square", "10", "--dpi", "2400"],
    ],
)
def test_an_absurd_raster_is_refused_before_any_work(tmp_path, capsys, argv):
    out = tmp_path / "t.png"
    assert main(["print", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "lower --dpi or write .svg" in err and "\n" not in err and "Traceback" not in err
    assert not out.exists()
    # the same target as SVG is a few kB of text
    assert main(["print", *argv, "--out", str(tmp_path / "t.svg")]) == 0
