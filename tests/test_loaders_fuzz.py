"""Property-based: random and mutated input files reach the loaders, and only the project's
own error types come out — never a cv2.error, KeyError, UnicodeDecodeError, a hang...

Every loader starts from a real file (data/example-run/calibration.yaml, data/default.toml,
data/scenarios/paper.toml, a copy of data/example-run) and mutates bytes, lines or values.
The allowed errors are the ones the commands turn into one line and exit 2:
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from wmrtrack.app.config import DATA_DIR, DEFAULT_CONFIG, load_config
from wmrtrack.app.errors import UserError
from wmrtrack.app.recording import RecordingError, RecordingReader
from wmrtrack.app.replay import frame_events, read_run_info, recorded_log
from wmrtrack.app.runlog import RunLogError
from wmrtrack.app.sim.scenario import load_scenario
from wmrtrack.calibration.calib_file import load_calibration
from wmrtrack.calibration.errors import CalibrationError

# the project's error types a loader may raise (MarkerError, PathError, BoardError and
# CameraModelError are turned into these by the loaders)
PROJECT_ERRORS = (CalibrationError, UserError, RecordingError, RunLogError)

EXAMPLE = DATA_DIR / "example-run"
CALIBRATION = (EXAMPLE / "calibration.yaml").read_bytes()
DEFAULT_TOML = DEFAULT_CONFIG.read_bytes()
SCENARIO = (DATA_DIR / "scenarios" / "paper.toml").read_bytes()
N_FRAMES = 3  # the fuzzed recording keeps its first frames only: decoding is the slow part

FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# values that have broken parsers before: wrong types, non-finite, huge, empty, nested
NASTY_TEXT = [
    ".nan",
    "nan",
    "-.inf",
    "inf",
    "-1",
    "0",
    "1e308",
    "1e400",
    "99999999999999999999999",
    "[1, 2]",
    "[]",
    "{a: 1}",
    "{}",
    "''",
    '""',
    "!!opencv-matrix",
    "rows: 2",
    "dt: q",
    "[[[[[[[[",
    "\x00",
    "\xff",
    "---",
    "%YAML:1.0",
    ": :",
    "true",
    "é",
]


# ------------------------------------------------------------------ byte and line mutations


@st.composite
def mutated_bytes(draw: st.DrawFn, original: bytes) -> bytes:
    """``original`` with a few edits: bytes flipped, deleted, inserted, lines dropped or
    duplicated, a value replaced by a nasty one, or the file cut short."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 4))):
        # mostly edits that keep the file parseable, so that the checks behind the parser
        # get their share
        op = draw(
            st.sampled_from(
                ["nasty", "nasty", "cell", "cell", "line", "flip", "delete", "insert", "truncate"]
            )
        )
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[pos] = draw(st.integers(0, 255))
        elif op == "delete":
            del data[pos : pos + draw(st.integers(1, 64))]
        elif op == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif op == "nasty":
            # replace the value after the next ':' or '=' on a line
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            line = lines[i]
            cut = max(line.find(b":"), line.find(b"="))
            token = draw(st.sampled_from(NASTY_TEXT)).encode("utf-8", "surrogateescape")
            lines[i] = (line[: cut + 1] + b" " + token) if cut >= 0 else token
            data = bytearray(b"\n".join(lines))
        elif op == "cell":
            # replace one comma-separated cell of a line (CSV rows, YAML and TOML lists)
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            cells = lines[i].split(b",")
            j = draw(st.integers(0, len(cells) - 1))
            cells[j] = draw(st.sampled_from(NASTY_TEXT)).encode("utf-8", "surrogateescape")
            lines[i] = b",".join(cells)
            data = bytearray(b"\n".join(lines))
        elif op == "line":
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            if draw(st.booleans()):
                del lines[i]
            else:
                lines.insert(i, lines[i])
            data = bytearray(b"\n".join(lines))
        else:
            data = data[:pos]
    return bytes(data)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _refused(exc: Exception) -> None:
    """Record which check refused the input (``--hypothesis-show-statistics``), to see that
    the mutations reach past the first one."""
    text = re.sub(r"/tmp/\S*?(?=: |$| )", "FILE", str(exc))
    event(f"refused: {type(exc).__name__}: {text[:50]}")


@contextlib.contextmanager
def _no_hang(seconds: int = 20) -> Iterator[None]:
    """A loader that blocks (a FIFO opened, a parse that never ends) fails the test instead
    of hanging the suite."""

    def _timeout(signum: int, frame: object) -> None:
        raise TimeoutError(f"a loader took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


# ------------------------------------------------------------------ calibration files


@FUZZ
@given(data=mutated_bytes(CALIBRATION))
def test_mutated_calibration_files(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp, _no_hang():
        path = _write(Path(tmp) / "calibration.yaml", data)
        try:
            calib = load_calibration(path)
        except PROJECT_ERRORS as exc:
            _refused(exc)
            return
        event("accepted")
        # accepted: it is a usable camera
        assert calib.image_size[0] >= 1 and calib.image_size[1] >= 1
        if calib.has_floor:
            calib.camera_model()


PLAUSIBLE = st.sampled_from(["1100.", "0.", "639.5", "359.5", "1.", "-0.12", "1280", "720"])
NUMBER_TEXT = st.one_of(
    PLAUSIBLE,
    PLAUSIBLE,
    PLAUSIBLE,
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda v: {"nan": ".nan", "inf": ".inf", "-inf": "-.inf"}.get(repr(v), repr(v))
    ),
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(NASTY_TEXT),
)


@st.composite
def calibration_fields(draw: st.DrawFn) -> bytes:
    """A well-formed OpenCV YAML file with random field values: rows, cols, dt, data
    counts and numbers that do not fit, sizes that make no sense — each field mostly
    right, so that every check behind the parser is reached."""

    def mostly(right: str, other: st.SearchStrategy[str], in_20: int = 16) -> str:
        return right if draw(st.integers(0, 19)) < in_20 else draw(other)

    def matrix(name: str, rows: int, cols: int, right: list[str]) -> str:
        r = mostly(str(rows), NUMBER_TEXT)
        c = mostly(str(cols), NUMBER_TEXT)
        dt = mostly("d", st.sampled_from(["f", "i", "u", "c", "3d", "x", "''"]))
        n = int(mostly(str(rows * cols), st.integers(0, 12).map(str)))
        data = ", ".join(mostly(right[i % len(right)], NUMBER_TEXT, in_20=19) for i in range(n))
        return (
            f"{name}: !!opencv-matrix\n   rows: {r}\n   cols: {c}\n   dt: {dt}\n"
            f"   data: [ {data} ]\n"
        )

    text = "%YAML:1.0\n---\n"
    text += f"image_width: {mostly('1280', NUMBER_TEXT)}\n"
    text += f"image_height: {mostly('720', NUMBER_TEXT)}\n"
    k = ["1100.", "0.", "639.5", "0.", "1100.", "359.5", "0.", "0.", "1."]
    text += matrix("camera_matrix", 3, 3, k)
    text += matrix("distortion_coefficients", 1, 5, ["-0.12", "0.03", "0.", "0.", "0."])
    if draw(st.booleans()):
        text += matrix("floor_to_camera_rvec", 3, 1, ["2.99", "0.", "0."])
        text += matrix("floor_to_camera_tvec", 3, 1, ["-0.65", "0.64", "1.93"])
    if draw(st.booleans()):
        # fixed floor markers: id, then four corners' floor x y [m]
        row = ["40.", "0.1", "0.2", "0.18", "0.2", "0.18", "0.12", "0.1", "0.12"]
        text += matrix("floor_markers", 1, 9, row)
        names = st.sampled_from(["DICT_4X4_50", "DICT_NOPE", "getPredefinedDictionary", "''"])
        text += f"floor_markers_dictionary: {mostly('DICT_4X4_50', names | NUMBER_TEXT)}\n"
    text += f"rms_px: {mostly('0.1', NUMBER_TEXT)}\nn_views: {mostly('8', NUMBER_TEXT)}\n"
    return text.encode("utf-8", "surrogatepass")


@FUZZ
@given(
    data=st.binary(max_size=512)
    | st.text(max_size=256).map(lambda t: t.encode("utf-8", "surrogatepass"))
    | calibration_fields()
)
def test_random_calibration_files(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp, _no_hang():
        path = _write(Path(tmp) / "calibration.yaml", data)
        try:
            load_calibration(path)
        except PROJECT_ERRORS as exc:
            _refused(exc)
            return
        event("accepted")


# ------------------------------------------------------------------ configs and scenarios

SCALARS = (
    st.floats(allow_nan=True, allow_infinity=True)
    | st.integers(-(2**63), 2**63 - 1)
    | st.booleans()
    | st.text(max_size=12)
)
TOML_VALUES = st.recursive(
    SCALARS,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.text(min_size=1, max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)


def _paths(tree: dict[str, Any], prefix: tuple = ()) -> list[tuple]:
    """Every key path in a nested dict, tables and leaves."""
    out = []
    for k, v in tree.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out += _paths(v, (*prefix, k))
        elif isinstance(v, list):
            for i, item in enumerate(v):
                out.append((*prefix, k, i))
                if isinstance(item, dict):
                    out += _paths(item, (*prefix, k, i))
    return out


@st.composite
def mutated_tree(draw: st.DrawFn, original: bytes) -> dict[str, Any]:
    """The parsed TOML with a few keys set to random values, removed, or added."""
    tree = tomllib.loads(original.decode())
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(tree)
        where = draw(st.sampled_from(paths))
        node: Any = tree
        for k in where[:-1]:
            node = node[k]
        op = draw(st.sampled_from(["set", "set", "delete", "add"]))
        if op == "set":
            node[where[-1]] = draw(TOML_VALUES)
        elif op == "delete":
            del node[where[-1]]
        elif isinstance(node, dict):
            node[draw(st.text(min_size=1, max_size=8))] = draw(TOML_VALUES)
    return tree


def _toml_bytes(tree: dict[str, Any]) -> bytes:
    try:
        return tomli_w.dumps(tree).encode()
    except (TypeError, ValueError):  # tomli_w cannot write e.g. a list of tables and scalars
        return json.dumps(tree, default=str).encode()


@FUZZ
@given(
    content=mutated_tree(DEFAULT_TOML).map(_toml_bytes) | mutated_bytes(DEFAULT_TOML),
    override=st.none()
    | st.tuples(
        st.sampled_from(_paths(tomllib.loads(DEFAULT_TOML.decode()))),
        st.sampled_from([*NASTY_TEXT, "1e6", "-2.0", "'x'"]),
    ),
)
def test_mutated_configs(content: bytes, override: tuple | None) -> None:
    overrides = []
    if override is not None:
        overrides = [".".join(map(str, override[0])) + "=" + override[1]]
    with tempfile.TemporaryDirectory() as tmp, _no_hang():
        path = _write(Path(tmp) / "config.toml", content)
        try:
            cfg = load_config(path, overrides)
        except PROJECT_ERRORS as exc:
            _refused(exc)
            return
        event("accepted")
        # accepted: every number is finite (a NaN must never get through)
        for section in vars(cfg).values():
            for value in vars(section).values():
                for v in value if isinstance(value, tuple) else (value,):
                    assert not (isinstance(v, float) and not math.isfinite(v))


@FUZZ
@given(content=mutated_tree(SCENARIO).map(_toml_bytes) | mutated_bytes(SCENARIO))
def test_mutated_scenarios(content: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp, _no_hang():
        path = _write(Path(tmp) / "scenario.toml", content)
        try:
            scenario = load_scenario(str(path))
        except PROJECT_ERRORS as exc:
            _refused(exc)
            return
        event("accepted")
        assert all(math.isfinite(v) for v in scenario.start_point_xy_m)
        assert 0 < scenario.path.length_m <= 100.0


# ------------------------------------------------------------------ recordings


def _mini_recording(folder: Path) -> None:
    """data/example-run cut to its first frames and ticks, as a folder to mutate."""
    shutil.copytree(EXAMPLE, folder, ignore=shutil.ignore_patterns("frames"))
    (folder / "frames").mkdir()
    lines = (EXAMPLE / "frames.csv").read_text().splitlines(keepends=True)[: N_FRAMES + 1]
    (folder / "frames.csv").write_text("".join(lines))
    column = lines[0].strip().split(",").index("file")  # format 2 adds the pose after it
    for line in lines[1:]:
        name = line.strip().split(",")[column]
        shutil.copyfile(EXAMPLE / name, folder / name)
    log = (EXAMPLE / "log.csv").read_text().splitlines(keepends=True)[:40]
    (folder / "log.csv").write_text("".join(log))


RECORDING_FILES = [
    "log.csv",
    "frames.csv",
    "run.json",
    "recording.json",
    "config.json",
    "calibration.yaml",
    "frames/000001.jpg",
]
JSON_VALUES = st.recursive(
    st.none() | SCALARS,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=10,
)


@st.composite
def recording_damage(draw: st.DrawFn) -> list[tuple[str, str, Any]]:
    """A few (file, kind, payload) edits to apply to a mini recording."""
    edits = []
    for _ in range(draw(st.integers(1, 3))):
        name = draw(st.sampled_from(RECORDING_FILES))
        kind = draw(st.sampled_from(["bytes", "bytes", "json", "delete", "folder", "fifo"]))
        payload: Any = None
        if kind == "bytes":
            src = EXAMPLE / name if name != "log.csv" else None
            original = src.read_bytes() if src is not None else b""
            if name == "log.csv":
                original = "".join(
                    (EXAMPLE / "log.csv").read_text().splitlines(keepends=True)[:40]
                ).encode()
            payload = draw(mutated_bytes(original[:4096]))
        elif kind == "json":
            payload = draw(JSON_VALUES)
        edits.append((name, kind, payload))
    return edits


def _apply(folder: Path, edits: list[tuple[str, str, Any]]) -> None:
    for name, kind, payload in edits:
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
        if kind == "bytes":
            path.write_bytes(payload)
        elif kind == "json":
            path.write_text(json.dumps(payload))
        elif kind == "folder":
            path.mkdir()
        elif kind == "fifo":
            os.mkfifo(path)


def load_recording(folder: Path) -> int:
    """What `wmrtrack replay` reads before vision runs: the folder, run.json, the recorded
    config, the calibration, the log and every frame. Returns the frames read."""
    reader = RecordingReader(folder)
    read_run_info(reader)
    load_config(base=reader.config(), base_name=str(folder / "config.json"))
    camera = load_calibration(folder / "calibration.yaml").camera_model()
    recorded_log(reader)
    return sum(1 for _ in frame_events(reader, camera.image_size))


def test_the_mini_recording_loads() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        _mini_recording(Path(tmp) / "rec")
        assert load_recording(Path(tmp) / "rec") == N_FRAMES


@settings(FUZZ, max_examples=120)
@given(edits=recording_damage())
def test_damaged_recordings(edits: list[tuple[str, str, Any]]) -> None:
    with tempfile.TemporaryDirectory() as tmp, _no_hang():
        folder = Path(tmp) / "rec"
        _mini_recording(folder)
        _apply(folder, edits)
        try:
            load_recording(folder)
        except PROJECT_ERRORS as exc:
            _refused(exc)
            return
        event("accepted")
