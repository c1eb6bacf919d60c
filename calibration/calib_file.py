"""The calibration file: OpenCV-style YAML through cv2.FileStorage.

Fields: ``camera_matrix`` (3x3), ``distortion_coefficients`` (4, 5 or 8), ``image_width``,
``image_height``; optional ``floor_to_camera_rvec`` and ``floor_to_camera_tvec`` (3 each,
X_cam = R(rvec)·X_floor + tvec, tvec in metres); metadata ``rms_px``, ``floor_rms_px``,
``board``, ``n_views``, ``calibration_time``. Optional, for the uncertainty
(calibration/uncertainty.py): ``std_deviations_intrinsics`` (OpenCV's stdDeviationsIntrinsics
for fx fy cx cy and the distortion coefficients), ``intrinsics_covariance`` (P×P, same
order), ``calibration_covariance`` ((P+6)×(P+6): θ and the floor pose's small rotation ω
[rad] and shift [m] of floor_to_camera), ``calibration_corners_px`` (N×2, the corners the
intrinsics saw), ``floor_corners_px`` (N×2, the floor board's). Files without them load
with no uncertainty. Optional, for `calibrate check` and `run` without the floor board
(calibration/floor_markers.py): ``floor_markers`` (N×9: a fixed floor marker's id, then its
four corners' floor x y [m] in ArUco order) and ``floor_markers_dictionary`` (their ArUco
dictionary); files without them load with none. This is the package's one module that
touches files; every problem raises :class:`CalibrationError` naming the field.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from wmrtrack.calibration.camera import CameraModel, CameraModelError
from wmrtrack.calibration.errors import CalibrationError
from wmrtrack.calibration.floor_markers import FloorMarkers


@dataclass(frozen=True)
class Calibration:
    """Intrinsics, optionally floor extrinsics, and how they were obtained."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    rvec: np.ndarray | None = None
    tvec: np.ndarray | None = None
    rms_px: float | None = None
    floor_rms_px: float | None = None
    board: str = ""
    n_views: int = 0
    calibration_time: str = ""
    std_deviations_intrinsics: np.ndarray | None = None  # (P,)
    intrinsics_covariance: np.ndarray | None = None  # (P, P)
    calibration_covariance: np.ndarray | None = None  # (P+6, P+6)
    calibration_corners_px: np.ndarray | None = None  # (N, 2)
    floor_corners_px: np.ndarray | None = None  # (N, 2)
    floor_markers: FloorMarkers | None = None

    @property
    def covariance(self) -> np.ndarray | None:
        """The best covariance there is: with the floor pose if known, else intrinsics only."""
        if self.calibration_covariance is not None and self.has_floor:
            return self.calibration_covariance
        return self.intrinsics_covariance

    @property
    def has_floor(self) -> bool:
        return self.rvec is not None and self.tvec is not None

    @classmethod
    def of_camera(cls, camera: CameraModel, **fields: Any) -> Calibration:
        """The calibration that holds ``camera`` (intrinsics and floor pose), with ``fields``
        (board, floor_markers, …) as given: the inverse of :meth:`camera_model`."""
        return cls(
            camera.camera_matrix,
            camera.dist_coeffs,
            camera.image_size,
            camera.rvec,
            camera.tvec,
            **fields,
        )

    def camera_model(self) -> CameraModel:
        """The full camera model; needs the floor extrinsics."""
        if not self.has_floor:
            raise CalibrationError(
                "floor_to_camera_rvec: missing (intrinsics only; run `wmrtrack calibrate floor`)"
            )
        return CameraModel(
            self.camera_matrix, self.dist_coeffs, self.image_size, self.rvec, self.tvec
        )

    def intrinsics_model(self) -> CameraModel:
        """The intrinsics with the camera's pose set to the identity (for solvePnP etc.)."""
        return CameraModel(
            self.camera_matrix, self.dist_coeffs, self.image_size, np.zeros(3), np.zeros(3)
        )


def save_calibration(path: str | Path, calib: Calibration) -> None:
    """Write ``calib`` to ``path`` atomically (a failed write leaves no partial file)."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, name = tempfile.mkstemp(suffix=".yaml", dir=directory)
    os.close(fd)
    # mkstemp's name is absolute; a relative one stays relative: OpenCV crashes (SIGSEGV)
    # on an absolute path through a folder whose name is not UTF-8
    tmp = str(directory / Path(name).name)
    try:
        fs = cv2.FileStorage(tmp, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        fs.write("image_width", int(calib.image_size[0]))
        fs.write("image_height", int(calib.image_size[1]))
        fs.write("camera_matrix", np.asarray(calib.camera_matrix, dtype=np.float64))
        fs.write(
            "distortion_coefficients",
            np.asarray(calib.dist_coeffs, dtype=np.float64).reshape(1, -1),
        )
        if calib.has_floor:
            fs.write("floor_to_camera_rvec", np.asarray(calib.rvec, np.float64).reshape(3, 1))
            fs.write("floor_to_camera_tvec", np.asarray(calib.tvec, np.float64).reshape(3, 1))
        if calib.rms_px is not None:
            fs.write("rms_px", float(calib.rms_px))
        if calib.floor_rms_px is not None:
            fs.write("floor_rms_px", float(calib.floor_rms_px))
        for name in _ARRAY_FIELDS:
            value = getattr(calib, name)
            if value is not None:
                arr = np.asarray(value, np.float64)
                fs.write(name, arr.reshape(1, -1) if arr.ndim == 1 else arr)
        if calib.floor_markers is not None:
            fs.write("floor_markers", calib.floor_markers.as_rows())
            fs.write("floor_markers_dictionary", calib.floor_markers.dictionary)
        fs.write("board", calib.board)
        fs.write("n_views", int(calib.n_views))
        fs.write("calibration_time", calib.calibration_time)
        fs.release()
        # mkstemp makes the file private (0600): give it the mode open() would have (the
        # calibration is read by other users' runs and copied into recordings)
        mask = os.umask(0o022)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# Largest image side accepted [px]: beyond any camera sensor, and it keeps a corrupt size
# from allocating a gigantic undistortion map.
MAX_IMAGE_SIDE_PX = 100_000

# What the OpenCV binding raises on a malformed node (a wrong `dt`, `rows × cols` not
# matching `data`, a sequence where a map belongs) or on text it cannot decode.
_PARSE_ERRORS = (cv2.error, SystemError, ValueError, TypeError, OverflowError, UnicodeError)


# optional arrays: name -> (kind, largest number of rows); kind "vector" or "square" or
# "points" (N × 2)
_ARRAY_FIELDS = {
    "std_deviations_intrinsics": ("vector", 18),
    "intrinsics_covariance": ("square", 18),
    "calibration_covariance": ("square", 24),
    "calibration_corners_px": ("points", 200_000),
    "floor_corners_px": ("points", 100_000),
}


def _array(fs: cv2.FileStorage, name: str) -> np.ndarray | None:
    kind, limit = _ARRAY_FIELDS[name]
    node = fs.getNode(name)
    if node.empty() or node.isNone():
        return None
    rows = node.getNode("rows") if node.isMap() else None
    cols = node.getNode("cols") if node.isMap() else None
    if rows is None or not (rows.isInt() and cols.isInt()):
        raise CalibrationError(f"{name}: not a matrix (expected !!opencv-matrix with rows, cols)")
    r, c = int(rows.real()), int(cols.real())
    if not (1 <= r <= limit and 1 <= c <= max(limit, 2)):
        raise CalibrationError(f"{name}: {r} × {c} is not a plausible size")
    if kind == "points" and c != 2:
        raise CalibrationError(f"{name}: must have 2 columns, got {c}")
    if kind == "square" and r != c:
        raise CalibrationError(f"{name}: must be square, got {r} × {c}")
    if kind == "vector" and r != 1:
        raise CalibrationError(f"{name}: must be one row, got {r}")
    mat = _matrix(fs, name, (r * c,), True)
    if kind in ("vector", "square") and not np.all(np.isfinite(mat)):
        raise CalibrationError(f"{name}: contains non-finite values")
    return mat.reshape(-1) if kind == "vector" else mat


# element types of an !!opencv-matrix this reader accepts (double, float, int)
_MATRIX_DTYPES = ("d", "f", "i")


def _matrix(fs: cv2.FileStorage, name: str, sizes: tuple[int, ...], required: bool):
    """An ``!!opencv-matrix`` read element by element.

    Not ``FileNode.mat()``: on a damaged node (``rows: abc``, a huge ``rows``) it tries to
    allocate tens of gigabytes or aborts the whole process, which no ``except`` can catch.
    """
    node = fs.getNode(name)
    if node.empty() or node.isNone():
        if required:
            raise CalibrationError(f"{name}: missing")
        return None
    if not node.isMap() or not {"rows", "cols", "dt", "data"} <= set(node.keys()):
        raise CalibrationError(f"{name}: not a matrix (expected !!opencv-matrix with rows, cols)")
    shape = []
    for key in ("rows", "cols"):
        v = node.getNode(key)
        value = v.real() if (v.isInt() or v.isReal()) else math.nan
        if not (math.isfinite(value) and value == int(value) and 1 <= value <= max(sizes)):
            raise CalibrationError(f"{name}: {key} must be an integer in [1, {max(sizes)}]")
        shape.append(int(value))
    dt = node.getNode("dt")
    if not (dt.isString() and dt.string() in _MATRIX_DTYPES):
        raise CalibrationError(f"{name}: dt must be one of {', '.join(_MATRIX_DTYPES)}")
    data = node.getNode("data")
    n = shape[0] * shape[1]
    if not data.isSeq() or data.size() != n:
        count = data.size() if data.isSeq() else "no list of"
        raise CalibrationError(
            f"{name}: rows × cols = {shape[0]} × {shape[1]} does not match the {count} "
            "values in data"
        )
    if n not in sizes:
        raise CalibrationError(f"{name}: has {n} values, expected {' or '.join(map(str, sizes))}")
    values = []
    for i in range(n):
        item = data.at(i)
        if not (item.isInt() or item.isReal()):
            raise CalibrationError(f"{name}: data[{i}] is not a number")
        values.append(item.real())
    mat = np.array(values, dtype=np.float64).reshape(shape)
    if not np.isfinite(mat).all():
        raise CalibrationError(f"{name}: contains non-finite values")
    return mat


def _first_line(exc: BaseException) -> str:
    """cv2.error messages span lines and start with the OpenCV source location; the binding
    hides the parser's message in the SystemError's cause."""
    if isinstance(exc, SystemError) and exc.__cause__ is not None:
        exc = exc.__cause__
    text = str(exc).strip()
    if "error: " in text:
        text = text.split("error: ", 1)[1]
    text = text.replace(" in function ", " in ")
    return text.splitlines()[0] if text else type(exc).__name__


def _number(fs: cv2.FileStorage, name: str) -> float | None:
    node = fs.getNode(name)
    if node.empty() or node.isNone():
        return None
    if not (node.isInt() or node.isReal()):
        raise CalibrationError(f"{name}: not a number")
    return float(node.real())


def _image_side(fs: cv2.FileStorage, name: str) -> int:
    value = _number(fs, name)
    if value is None:
        raise CalibrationError(f"{name}: missing")
    if not (math.isfinite(value) and value == int(value) and 1 <= value <= MAX_IMAGE_SIDE_PX):
        raise CalibrationError(
            f"{name}: must be an integer in [1, {MAX_IMAGE_SIDE_PX}] px, got {value:g}"
        )
    return int(value)


def _optional_real(fs: cv2.FileStorage, name: str) -> float | None:
    value = _number(fs, name)
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise CalibrationError(f"{name}: must be a finite number ≥ 0, got {value:g}")
    return value


def _count(fs: cv2.FileStorage, name: str) -> int:
    value = _number(fs, name)
    if value is None:
        return 0
    if not (math.isfinite(value) and value == int(value) and 0 <= value <= 1_000_000):
        raise CalibrationError(f"{name}: must be an integer ≥ 0, got {value:g}")
    return int(value)


def _optional_string(fs: cv2.FileStorage, name: str) -> str:
    node = fs.getNode(name)
    return node.string() if node.isString() else ""


class _Field:
    """The field being read, so that an unexpected parser error still names it."""

    name = "(file)"

    def __call__(self, name: str) -> str:
        self.name = name
        return name


# more fixed floor markers than any dictionary in use has ids (DICT_ARUCO_ORIGINAL: 1024)
MAX_FLOOR_MARKERS = 1024


def _floor_markers(fs: cv2.FileStorage, at: _Field) -> FloorMarkers | None:
    node = fs.getNode(at("floor_markers"))
    if node.empty() or node.isNone():
        return None
    rows = node.getNode("rows") if node.isMap() else None
    if rows is None or not rows.isInt() or not 1 <= int(rows.real()) <= MAX_FLOOR_MARKERS:
        raise CalibrationError(
            f"floor_markers: rows must be an integer in [1, {MAX_FLOOR_MARKERS}] (one a marker)"
        )
    n = int(rows.real())
    mat = _matrix(fs, "floor_markers", (9 * n,), True)
    dictionary = _optional_string(fs, at("floor_markers_dictionary"))
    if not dictionary:
        raise CalibrationError("floor_markers_dictionary: missing (floor_markers are there)")
    at("floor_markers")
    return FloorMarkers.from_rows(dictionary, mat.reshape(n, -1))


def _check_covariance_sizes(calib: Calibration) -> None:
    p = 4 + calib.dist_coeffs.size
    for name, n in (
        ("std_deviations_intrinsics", p),
        ("intrinsics_covariance", p),
        ("calibration_covariance", p + 6),
    ):
        value = getattr(calib, name)
        if value is not None and value.shape[0] != n:
            raise CalibrationError(
                f"{name}: has {value.shape[0]} rows, expected {n} "
                f"(4 + {calib.dist_coeffs.size} distortion coefficients"
                + (" + 6 pose)" if n == p + 6 else ")")
            )


# a lens's distortion coefficients: |k1| is below ~1 for most lenses, and the rational
# model's higher terms stay within tens; a coefficient of 1e30 (a typo, a corrupted file)
# made every pixel's undistortion NaN and reported "the camera has moved" by 1e31 px
MAX_DISTORTION_COEFF = 1e4


def _check_distortion(calib: Calibration) -> None:
    big = np.abs(calib.dist_coeffs) > MAX_DISTORTION_COEFF
    if big.any():
        i = int(np.argmax(big))
        raise CalibrationError(
            f"distortion_coefficients: coefficient {i} is {calib.dist_coeffs[i]:g}, beyond "
            f"±{MAX_DISTORTION_COEFF:g}: no lens distorts that much"
        )


def _check_principal_point(calib: Calibration) -> None:
    """A lens's optical axis meets the sensor inside the image; a principal point far
    outside it is a mistyped or corrupted matrix, which would map every pixel to nonsense."""
    w, h = calib.image_size
    cx, cy = float(calib.camera_matrix[0, 2]), float(calib.camera_matrix[1, 2])
    if not (0.0 <= cx <= w and 0.0 <= cy <= h):
        raise CalibrationError(
            f"camera_matrix: principal point ({cx:g}, {cy:g}) px lies outside the {w}x{h} image"
        )


def _check_floor_in_view(model: CameraModel) -> None:
    """The floor pose must put the camera above the floor (z > 0, the side the robot's
    marker is on) and the floor in the picture: a camera on the floor plane or looking away
    from it has no pixel that maps to a floor point, and vision would divide by that."""
    height_m = float(model.camera_centre_m[2])
    if not height_m > 0.0:
        raise CalibrationError(
            f"floor_to_camera_rvec/tvec: the camera is {height_m:.3g} m from the floor, not "
            "above it (tvec of the board seen from the camera?)"
        )
    w, h = model.image_size
    grid = np.array([[u, v] for u in np.linspace(0, w - 1, 5) for v in np.linspace(0, h - 1, 5)])
    if not np.isfinite(model.intersect_plane(grid, 0.0)).all(axis=1).any():
        raise CalibrationError(
            "floor_to_camera_rvec/tvec: the camera looks away from the floor (no pixel sees it)"
        )


def load_calibration(
    path: str | Path, expected_image_size: tuple[int, int] | None = None
) -> Calibration:
    """Read a calibration file; with ``expected_image_size`` also check it matches the camera.

    Raises
    ------
    CalibrationError
        Missing, unreadable or malformed file; the message names the file and the field.
    """
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such file")
    if path.is_file() and path.stat().st_size == 0:
        raise CalibrationError(f"{path}: not a calibration file (empty)")
    if not path.is_file():
        # a FIFO or a device would block the parser (or never end): refuse before opening
        raise CalibrationError(f"{path}: not a regular file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    except _PARSE_ERRORS as exc:  # the binding wraps parse errors in SystemError
        raise CalibrationError(
            f"{path}: not a calibration file (unreadable YAML: {_first_line(exc)})"
        ) from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: not a calibration file (cannot be parsed)")
    at = _Field()
    try:
        try:
            if not fs.root().isMap():
                # a top-level sequence or scalar: getNode() would assert
                raise CalibrationError(
                    "not a calibration file (expected a map of fields such as camera_matrix)"
                )
            k = _matrix(fs, at("camera_matrix"), (9,), True).reshape(3, 3)
            dist = _matrix(fs, at("distortion_coefficients"), (4, 5, 8), True).reshape(-1)
            size = (_image_side(fs, at("image_width")), _image_side(fs, at("image_height")))
            rvec = _matrix(fs, at("floor_to_camera_rvec"), (3,), False)
            tvec = _matrix(fs, at("floor_to_camera_tvec"), (3,), False)
            if (rvec is None) != (tvec is None):
                missing = "floor_to_camera_tvec" if tvec is None else "floor_to_camera_rvec"
                raise CalibrationError(f"{missing}: missing (the other half of the pose is there)")
            calib = Calibration(
                camera_matrix=k,
                dist_coeffs=dist,
                image_size=size,
                rvec=None if rvec is None else rvec.reshape(3),
                tvec=None if tvec is None else tvec.reshape(3),
                rms_px=_optional_real(fs, at("rms_px")),
                floor_rms_px=_optional_real(fs, at("floor_rms_px")),
                board=_optional_string(fs, at("board")),
                n_views=_count(fs, at("n_views")),
                calibration_time=_optional_string(fs, at("calibration_time")),
                **{name: _array(fs, at(name)) for name in _ARRAY_FIELDS},
                floor_markers=_floor_markers(fs, at),
            )
        except CalibrationError:
            raise
        except _PARSE_ERRORS as exc:
            raise CalibrationError(f"{at.name}: unreadable ({_first_line(exc)})") from None
        finally:
            fs.release()
        try:
            calib.intrinsics_model()  # validates K (positive focal lengths, last row)
        except CameraModelError as exc:
            raise CalibrationError(f"camera_matrix: {exc}") from exc
        _check_principal_point(calib)
        _check_distortion(calib)
        if calib.has_floor:
            try:
                model = calib.camera_model()
            except CameraModelError as exc:
                raise CalibrationError(f"floor_to_camera_rvec/tvec: {exc}") from exc
            _check_floor_in_view(model)
        _check_covariance_sizes(calib)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None
    if expected_image_size is not None and tuple(expected_image_size) != calib.image_size:
        w, h = expected_image_size
        raise CalibrationError(
            f"{path}: image_width/image_height {calib.image_size[0]}x{calib.image_size[1]} "
            f"do not match the camera's {w}x{h}"
        )
    return calib
