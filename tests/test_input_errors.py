"""Bad input through the commands a user types: exit 2 and one line naming the file and the
field (or the key and its range) — never a traceback, never a hang, nothing written.

Kinds: calibration files, recordings and bare videos, configs (one validation shared by
every command), scenarios, numeric options, `emulate --stdio` at end of input, and
degenerate calibrations.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.config import DATA_DIR, RANGES, Config, SyntheticCamera

EXAMPLE = DATA_DIR / "example-run"
CALIBRATION = (EXAMPLE / "calibration.yaml").read_text()
SCENARIO = (DATA_DIR / "scenarios" / "paper.toml").read_text()


@contextlib.contextmanager
def _no_hang(seconds: int = 60) -> Iterator[None]:
    """A command that blocks (a FIFO opened) fails the test instead of hanging the suite."""

    def _timeout(signum: int, frame: object) -> None:
        raise TimeoutError(f"the command took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _refused(capsys, argv: list[str], *needles: str) -> str:
    """Run the command in-process; assert exit 2 and one stderr line holding every needle."""
    capsys.readouterr()
    with _no_hang():
        code = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ calibration files


def _replace(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text
        return text.replace(old, new, 1)

    return edit


CALIBRATION_CASES = {
    "sequence-for-matrix": (
        _replace("camera_matrix: !!opencv-matrix", "camera_matrix: [1, 2, 3]\nx: !!opencv-matrix"),
        "camera_matrix: not a matrix",
    ),
    "scalar-for-matrix": (
        _replace("camera_matrix: !!opencv-matrix", "camera_matrix: 5\nx: !!opencv-matrix"),
        "camera_matrix: not a matrix",
    ),
    "rows-cols-mismatch": (
        _replace("rows: 3\n   cols: 3", "rows: 2\n   cols: 3"),
        "camera_matrix: rows × cols = 2 × 3 does not match the 9 values",
    ),
    "rows-not-a-number": (
        _replace("rows: 3\n   cols: 3", "rows: abc\n   cols: 3"),
        "camera_matrix: rows must be an integer",
    ),
    "bad-dt": (_replace("dt: d", "dt: q"), "camera_matrix: dt must be one of"),
    "nan-width": (_replace("image_width: 1280", "image_width: .nan"), "image_width: must be"),
    "zero-height": (_replace("image_height: 720", "image_height: 0"), "image_height: must be"),
    "negative-width": (_replace("image_width: 1280", "image_width: -5"), "image_width: must be"),
    "nan-in-matrix": (
        _replace("1100., 0., 639.5", ".nan, 0., 639.5"),
        "camera_matrix: contains non-finite values",
    ),
    "nan-in-pose": (
        _replace("-0.65000000000000002", ".nan"),
        "floor_to_camera_tvec: contains non-finite values",
    ),
    # geometry no camera can have: vision divided by it (NaN tape width, a traceback)
    "camera-on-the-floor": (
        _replace(
            "[ -0.65000000000000002, 0.64177437443589214, 1.92629843282847 ]", "[ 0., 0., 0. ]"
        ),
        "the camera is 0 m from the floor, not above it",
    ),
    "camera-under-the-floor": (
        _replace("1.92629843282847 ]", "-1.92629843282847 ]"),
        "not above it",
    ),
    "camera-looking-up": (
        lambda text: _replace("2.993239667170275", "0.")(
            _replace(
                "[ -0.65000000000000002, 0.64177437443589214, 1.92629843282847 ]", "[ 0., 0., -2. ]"
            )(text)
        ),
        "the camera looks away from the floor",
    ),
    "principal-point-outside": (
        _replace("639.5", "1e9"),
        "camera_matrix: principal point (1e+09, 359.5) px lies outside the 1280x720 image",
    ),
    "distortion-absurd": (
        _replace("data: [ -0.12,", "data: [ 1e30,"),
        "distortion_coefficients: coefficient 0 is 1e+30, beyond ±10000",
    ),
    "json": (lambda _: '{"image_width": 1280, "image_height": 720}', "camera_matrix: missing"),
    "truncated": (lambda text: text[:300], "not a calibration file (unreadable YAML"),
    "empty": (lambda _: "", "not a calibration file (empty)"),
    "top-level-list": (lambda _: "[1, 2, 3]\n", "not a calibration file"),
}


@pytest.mark.parametrize("case", CALIBRATION_CASES)
def test_bad_calibration_files(case: str, tmp_path: Path, capsys) -> None:
    edit, message = CALIBRATION_CASES[case]
    calib = tmp_path / "calibration.yaml"
    calib.write_text(edit(CALIBRATION))
    image = tmp_path / "frame.jpg"
    shutil.copyfile(EXAMPLE / "frames" / "000000.jpg", image)
    _refused(capsys, ["detect", "--calib", str(calib), str(image)], str(calib), message)


def test_binary_and_fifo_calibration_files(tmp_path: Path, capsys) -> None:
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    image = EXAMPLE / "frames" / "000000.jpg"
    _refused(capsys, ["detect", "--calib", str(binary), str(image)], str(binary), "not a cal")
    _refused(capsys, ["detect", "--calib", str(fifo), str(image)], "not a regular file")


def test_a_bad_calibration_in_a_recording_is_refused_by_replay(tmp_path: Path, capsys) -> None:
    rec = _copy_example(tmp_path)
    (rec / "calibration.yaml").write_text(CALIBRATION_CASES["rows-cols-mismatch"][0](CALIBRATION))
    _refused(capsys, _replay(rec, tmp_path), "calibration.yaml", "camera_matrix: rows × cols")


# ------------------------------------------------------------------ recordings


def _copy_example(tmp_path: Path) -> Path:
    rec = tmp_path / "rec"
    shutil.copytree(EXAMPLE, rec)
    return rec


def _replay(rec: Path, tmp_path: Path) -> list[str]:
    return ["replay", str(rec), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]


def _write(name: str, content: bytes | str) -> Callable[[Path], None]:
    def damage(rec: Path) -> None:
        path = rec / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)

    return damage


def _edit(name: str, old: str, new: str) -> Callable[[Path], None]:
    def damage(rec: Path) -> None:
        text = (rec / name).read_text()
        assert old in text
        (rec / name).write_text(text.replace(old, new, 1))

    return damage


def _edit_field(name: str, line: int, field: int, new: str | None) -> Callable[[Path], None]:
    """Replace (None: remove) field ``field`` of line ``line`` (1-based) of a CSV file."""

    def damage(rec: Path) -> None:
        lines = (rec / name).read_text().split("\n")
        cells = lines[line - 1].split(",")
        if new is None:
            del cells[field]
        else:
            cells[field] = new
        lines[line - 1] = ",".join(cells)
        (rec / name).write_text("\n".join(lines))

    return damage


def _fifo(name: str) -> Callable[[Path], None]:
    def damage(rec: Path) -> None:
        (rec / name).unlink()
        os.mkfifo(rec / name)

    return damage


def _small_frame(rec: Path) -> None:
    cv2.imwrite(str(rec / "frames" / "000003.jpg"), np.zeros((480, 640, 3), np.uint8))


def _deep_frame(rec: Path) -> None:
    (rec / "frames" / "000000.jpg").unlink()
    cv2.imwrite(str(rec / "frames" / "000000.png"), np.zeros((720, 1280), np.uint16))
    _edit("frames.csv", "frames/000000.jpg", "frames/000000.png")(rec)


RECORDING_CASES = {
    "log-empty": (_write("log.csv", ""), "log.csv: empty"),
    "log-missing": (lambda rec: (rec / "log.csv").unlink(), "log.csv: missing"),
    "log-header-only": (
        lambda rec: (rec / "log.csv").write_text(
            (EXAMPLE / "log.csv").read_text().split("\n")[0] + "\n"
        ),
        "log.csv: no ticks",
    ),
    "log-not-utf8": (_write("log.csv", b"t_s,phase\n\xff\xfe,x\n0.1,y\n"), "log.csv: not UTF-8"),
    "log-damaged-row": (
        _edit("log.csv", "\n0.005,", "\nabc,"),
        "log.csv: line 3: t_s: not a number",
    ),
    "log-short-row": (
        _edit_field("log.csv", 3, 1, None),
        "log.csv: line 3: 29 fields instead of 30",
    ),
    "log-no-header": (_write("log.csv", "a,b\n1,2\n"), "log.csv: not a run log"),
    "log-fifo": (_fifo("log.csv"), "log.csv: not a regular file"),
    "frames-empty": (_write("frames.csv", ""), "frames.csv is not a recording's frame list"),
    "frames-not-utf8": (_write("frames.csv", b"\xff\xfe\n"), "frames.csv: not UTF-8"),
    "frames-damaged-row": (
        _edit_field("frames.csv", 3, 1, "zzz"),
        "frames.csv: line 3: index, t_capture_s or t_processed_s is not a number",
    ),
    "frames-fifo": (_fifo("frames.csv"), "frames.csv: not a regular file"),
    # found by the review of bad inputs: each of these replayed a few frames, then exit 0
    "frames-out-of-order": (
        _edit_field("frames.csv", 3, 1, "100.0"),
        "frames.csv: line 4: frame 3 at t_capture_s 0.130685 comes after frame 2 at 100",
    ),
    "frames-index-back": (
        _edit_field("frames.csv", 4, 0, "1"),
        "frames.csv: line 4: frame 1 at t_capture_s",
    ),
    "log-time-back": (
        _edit_field("log.csv", 10, 0, "0.0"),
        "log.csv: line 10: t_s goes back",
    ),
    "log-infinite-wheel-speed": (
        _edit_field("log.csv", 100, 20, "inf"),
        "log.csv: line 100: wheel_r_radps: infinite",
    ),
    "run-not-json": (_write("run.json", "{nope"), "run.json: not valid JSON"),
    "run-wrong-type": (_write("run.json", '{"t_start_s": "x"}'), "run.json: t_start_s"),
    "run-list": (_write("run.json", "[1, 2]"), "run.json: expected a JSON object"),
    "run-bad-near": (
        _write("run.json", '{"start_near_xy_m": [NaN, 0.3]}'),
        "run.json: start_near_xy_m",
    ),
    "marker-not-json": (_write("recording.json", "xx"), "recording.json: not valid JSON"),
    "marker-wrong-type": (
        _edit("recording.json", '"closed": true', '"closed": "yes"'),
        "recording.json: closed: expected bool",
    ),
    "marker-missing-format": (
        _write("recording.json", '{"closed": true}'),
        "recording.json: format",
    ),
    "config-out-of-range": (
        _write("config.json", '{"limits": {"torque_max_nm": -1.0}}'),
        "config.json: limits.torque_max_nm = -1.0 is out of range (0, 100] N·m",
    ),
    "frame-other-size": (_small_frame, "000003.jpg: the frame is 640x480"),
    "frame-other-depth": (_deep_frame, "000000.png: a uint16 image"),
    "frame-undecodable": (
        _write("frames/000001.jpg", b"garbage"),
        "000001.jpg: not a decodable image",
    ),
    "frame-missing": (
        lambda rec: (rec / "frames" / "000005.jpg").unlink(),
        "000005.jpg: missing",
    ),
    "frame-fifo": (_fifo("frames/000002.jpg"), "000002.jpg: not a regular file"),
    "survey-undecodable": (_write("survey.jpg", b"garbage"), "survey.jpg: not a readable"),
}


@pytest.mark.parametrize("case", RECORDING_CASES)
def test_bad_recordings(case: str, tmp_path: Path, capsys) -> None:
    damage, message = RECORDING_CASES[case]
    rec = _copy_example(tmp_path)
    damage(rec)
    _refused(capsys, _replay(rec, tmp_path), str(rec), message)


def test_a_bare_video_of_another_size_than_the_calibration(tmp_path: Path, capsys) -> None:
    video = tmp_path / "small.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for _ in range(3):
        writer.write(np.full((480, 640, 3), 128, np.uint8))
    writer.release()
    calib = str(EXAMPLE / "calibration.yaml")
    argv = ["replay", str(video), "--calib", calib, "--out", str(tmp_path / "o"), "--quiet"]
    _refused(capsys, argv, "640x480", "1280x720")


def test_a_bare_video_replays_only_at_a_frame_rate_in_range(tmp_path: Path, capsys) -> None:
    """The video's rate becomes the loop's camera rate: a container claiming 0.001 fps, or
    --fps 1e-9, replayed the first frame only (stalled on the next) and exited 0."""
    import struct

    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (1280, 720))
    image = cv2.imread(str(EXAMPLE / "frames" / "000005.jpg"))
    for _ in range(5):
        writer.write(image)
    writer.release()
    data = bytearray(video.read_bytes())
    strh = data.index(b"strh") + 8  # AVISTREAMHEADER: dwScale, dwRate at +20, +24
    struct.pack_into("<II", data, strh + 20, 1000, 1)  # 1/1000 frames per second
    video.write_bytes(data)
    before = video.read_bytes()
    calib = str(EXAMPLE / "calibration.yaml")
    argv = ["replay", str(video), "--calib", calib, "--quiet", "--no-plots"]
    out = str(tmp_path / "o")
    _refused(capsys, [*argv, "--out", out], str(video), "0.001 Hz is out of range", "--fps")
    _refused(capsys, [*argv, "--out", out, "--fps", "1e-9"], "--fps", "out of range [1, 1000]")
    assert not (tmp_path / "o").exists()
    assert main([*argv, "--out", out, "--fps", "30"]) == 0  # the way out the message names
    assert video.read_bytes() == before


# ------------------------------------------------------------------ configs


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("limits.torque_max_nm=-1.0", "limits.torque_max_nm = -1.0 is out of range (0, 100] N·m"),
        ("camera.fps=0", "camera.fps = 0.0 is out of range [1, 1000] Hz"),
        ("synthetic.width=0", "synthetic.width = 0 is out of range [16, 8192] px"),
        ("rates.telemetry_hz=1e6", "rates.telemetry_hz = 1000000.0 is out of range [1, 2000] Hz"),
        ("gains.k2=nan", "gains.k2 = nan is out of range"),
        ("reference.speed_mps=inf", "reference.speed_mps = inf is out of range"),
        ("marker.offset_m=[0.0, nan]", "marker.offset_m = nan is out of range [-1, 1] m"),
        ("camera.exposure='bright'", "camera.exposure: expected float"),
        ("sim.seed=-1", "sim.seed = -1 is out of range [0, 4294967295]"),
    ],
)
def test_config_values_out_of_range(override: str, message: str, tmp_path: Path, capsys) -> None:
    # one validation at load time: `config show` and a command say the same
    shown = _refused(capsys, ["config", "show", "--set", override], "--set", message)
    out = str(tmp_path / "o")
    simmed = _refused(capsys, ["sim", "--set", override, "--out", out, "--quiet"], message)
    assert shown.split("error: ", 1)[1] == simmed.split("error: ", 1)[1]
    assert not (tmp_path / "o").exists()


def test_a_config_file_out_of_range_names_the_file(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[limits]\ntorque_max_nm = -2.0\n")
    _refused(capsys, ["config", "show", "--config", str(cfg)], str(cfg), "limits.torque_max_nm")


def test_every_numeric_config_key_has_a_range() -> None:
    missing = []
    for section in dataclasses.fields(Config):
        for f in dataclasses.fields(section.default_factory()):
            value = getattr(section.default_factory(), f.name)
            numeric = isinstance(value, int | float) and not isinstance(value, bool)
            numeric |= "float" in str(f.type) or "int" in str(f.type)
            if numeric and f"{section.name}.{f.name}" not in RANGES:
                missing.append(f"{section.name}.{f.name}")
    assert not missing
    # and the defaults lie inside them
    assert SyntheticCamera().fps in RANGES["synthetic.fps"]


# ------------------------------------------------------------------ scenarios


SCENARIO_CASES = {
    "nan-start": (
        _replace("point_xy_m = [0.27, 0.39]", "point_xy_m = [nan, 0.39]"),
        "robot_start.point_xy_m[0] = nan is out of range [-100, 100] m",
    ),
    "unknown-path-key": (
        _replace("start_heading_deg = 0.0", "start_heading_deg = 0.0\nstart_speed = 1"),
        "path: unknown key 'start_speed'",
    ),
    "unknown-start-key": (
        _replace("heading_deg = 5.0", "heading_deg = 5.0\nspeed_mps = 0.1"),
        "robot_start: unknown key 'speed_mps'",
    ),
    "1000-km": (
        _replace("line_m = 0.5", "line_m = 1e6"),
        "path.segments[0].line_m = 1000000.0 is out of range [0.001, 100] m",
    ),
    "million-degree-arc": (
        _replace("arc_angle_deg = 180.0", "arc_angle_deg = 1e6"),
        "path.segments[1].arc_angle_deg = 1000000.0 is out of range [-720, 720] deg",
    ),
    "long-in-total": (
        _replace(
            "arc_radius_m = 0.27, arc_angle_deg = 180.0", "arc_radius_m = 50, arc_angle_deg = 700"
        ),
        "the path is 611.4 m long, out of range (0, 100] m",
    ),
    "string-for-number": (
        _replace("line_m = 0.5", "line_m = '0.5'"),
        "path.segments[0].line_m: expected a number",
    ),
    "infinite-duration": (
        _replace("duration_s = 20.0", "duration_s = inf"),
        "duration_s = inf is out of range (0, 3600] s",
    ),
}


@pytest.mark.parametrize("case", SCENARIO_CASES)
def test_bad_scenarios(case: str, tmp_path: Path, capsys) -> None:
    edit, message = SCENARIO_CASES[case]
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(edit(SCENARIO))
    argv = ["sim", "--scenario", str(scenario), "--out", str(tmp_path / "o"), "--quiet"]
    _refused(capsys, argv, str(scenario), message)


def test_a_fifo_scenario_is_refused_not_waited_on(tmp_path: Path, capsys) -> None:
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    argv = ["sim", "--scenario", str(fifo), "--out", str(tmp_path / "o"), "--quiet"]
    _refused(capsys, argv, "not a regular file")


# ------------------------------------------------------------------ options and hangs


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["link-check", "--port", "/dev/null", "--seconds", "inf"],
            "--seconds: inf is out of range (0, 3600] s",
        ),
        (
            ["link-check", "--port", "/dev/null", "--rate-hz", "1e-9"],
            "--rate-hz: 1e-9 is out of range [1, 2000] Hz",
        ),
        (["sim", "--seconds", "inf"], "--seconds: inf is out of range (0, 3600] s"),
        (["sim", "--seconds", "nan"], "--seconds: nan is out of range"),
        (["sim", "--latency-frames", "1000"], "--latency-frames: 1000 is out of range [0, 30]"),
        (["sim", "--mass-factor", "0"], "--mass-factor: 0 is out of range [0.01, 100]"),
        (
            ["run", "--camera", "0", "--port", "x", "--seconds", "-1"],
            "--seconds: -1 is out of range",
        ),
        (["emulate", "--telemetry-hz", "1e6"], "--telemetry-hz: 1e6 is out of range [1, 2000] Hz"),
        (["emulate", "--watchdog-ms", "0"], "--watchdog-ms: 0 is out of range [1, 10000] ms"),
        (
            ["detect", "--calib", "c.yaml", "--marker-size", "-1", "x.png"],
            "--marker-size: -1 is out",
        ),
        (
            [
                "calibrate",
                "capture",
                "--board",
                "chessboard",
                "--square",
                "0.02",
                "--camera",
                "synthetic",
                "--out",
                "x",
                "--views",
                "0",
            ],
            "--views: 0 is out of range [1, 1000]",
        ),
    ],
)
def test_numeric_options_out_of_range(argv: list[str], message: str, capsys) -> None:
    _refused(capsys, argv, message)


def test_emulate_stdio_ends_at_end_of_input() -> None:
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", "emulate", "--stdio"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        timeout=60,
    )
    # interpreter start-up is most of it; before, it never ended
    assert proc.returncode == 0 and time.monotonic() - t0 < 30
    assert b"emulate: stopped" in proc.stderr


# ------------------------------------------------------------------ degenerate calibrations

CHARUCO = ["--board", "charuco", "--squares-x", "7", "--squares-y", "5"]
CHARUCO += ["--square", "0.04", "--marker", "0.03", "--dict", "DICT_5X5_100"]


@pytest.fixture(scope="module")
def three_views(tmp_path_factory) -> list[Path]:
    out = tmp_path_factory.mktemp("views")
    argv = ["calibrate", "capture", "--camera", "synthetic", "--out", str(out), *CHARUCO]
    # --max-frames: capture would go on until its coverage grid is complete
    assert main([*argv, "--views", "3", "--max-frames", "3"]) == 0
    views = sorted(out.glob("view_*.png"))
    assert len(views) == 3
    return views


def test_min_views_zero_is_refused(three_views: list[Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "k.yaml"
    argv = ["calibrate", "intrinsics", *CHARUCO, "--min-views", "0", "--out", str(out)]
    _refused(capsys, [*argv, *map(str, three_views)], "--min-views: 0 is out of range [2, 1000]")
    assert not out.exists()


def test_the_same_view_eight_times_is_refused(
    three_views: list[Path], tmp_path: Path, capsys
) -> None:
    out = tmp_path / "k.yaml"
    argv = ["calibrate", "intrinsics", *CHARUCO, "--out", str(out), *[str(three_views[0])] * 8]
    _refused(
        capsys, argv, "only 1 distinct usable view(s) (7 repeat an earlier view)", "--min-views 8"
    )
    assert not out.exists()


def test_too_few_views_names_min_views(three_views: list[Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "k.yaml"
    argv = ["calibrate", "intrinsics", *CHARUCO, "--out", str(out), *map(str, three_views)]
    _refused(capsys, argv, "only 3 distinct usable view(s)", "--min-views 8")
    assert not out.exists()
    # lowering it knowingly calibrates from the three distinct views
    capsys.readouterr()
    assert main([*argv, "--min-views", "3"]) == 0 and out.exists()


# ------------------------------------------------------------------ paths the file system refuses

LONG = "n" * 300  # longer than any file system's NAME_MAX (255)


@pytest.mark.parametrize(
    "argv",
    [
        ["config", "show", "--config", f"{LONG}.toml"],
        ["sim", "--camera", "none", "--seconds", "0.5", "--quiet", "--out", LONG],
        ["sim", "--scenario", f"{LONG}.toml"],
        ["detect", "--calib", f"{LONG}.yaml", str(EXAMPLE / "survey.jpg")],
        [
            "detect",
            "--calib",
            str(EXAMPLE / "calibration.yaml"),
            "--overlay",
            f"{LONG}.png",
            str(EXAMPLE / "survey.jpg"),
        ],
        ["replay", LONG],
        ["identify", str(EXAMPLE), "--out", f"{LONG}.toml"],
        ["print", "marker", "--out", f"{LONG}.svg"],
        ["run", "--camera", "synthetic", "--port", "/dev/null", "--out", LONG],
    ],
    ids=lambda argv: argv[0] + "-" + next(a for a in argv[1:] if LONG in a)[:1],
)
def test_a_name_too_long_is_one_line(argv: list[str], tmp_path: Path, monkeypatch, capsys) -> None:
    """Path.exists() and is_dir() raise ENAMETOOLONG instead of answering: every input and
    output check met it as a traceback. One line naming the path (shortened), exit 2."""
    monkeypatch.chdir(tmp_path)
    line = _refused(capsys, argv, "File name too long", "…")
    assert len(line) < 250
    assert list(tmp_path.iterdir()) == []


def test_a_file_where_a_folder_belongs_in_a_path_is_one_line(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("afile").write_text("keep\n")
    _refused(capsys, ["config", "show", "--config", "afile/x.toml"], "afile/x.toml")
    _refused(capsys, ["print", "marker", "--out", "afile/m.svg"], "afile")
    # an output folder under it said "File exists", which names nothing
    sim = ["sim", "--camera", "none", "--seconds", "0.5", "--quiet", "--no-plots"]
    _refused(capsys, [*sim, "--out", "afile/sub"], "afile is a file, not a folder")
    assert Path("afile").read_text() == "keep\n"


@pytest.mark.parametrize("url", ["not a url", "http://localhost:9876", "rerun+http://"])
@pytest.mark.parametrize("command", ["sim", "run"])
def test_a_viewer_address_that_is_not_one_is_refused(
    command: str, url: str, tmp_path: Path, capsys
) -> None:
    """rerun raised a RuntimeError (a traceback) for it, once the run was set up."""
    argv = {
        "sim": ["sim", "--camera", "none", "--seconds", "0.5", "--quiet"],
        "run": ["run", "--camera", "synthetic", "--port", "/dev/nonexistent"],
    }[command]
    out = tmp_path / "o"
    _refused(capsys, [*argv, "--out", str(out), "--connect", url], "--connect", "rerun+http://")
    assert not out.exists()


@pytest.mark.parametrize("closed", [0, 1])
def test_emulate_stdio_with_a_closed_stdin_or_stdout_is_one_line(closed: int) -> None:
    """Python makes sys.stdin/stdout None when fd 0/1 is closed at start: an AttributeError
    traceback before."""
    res = subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", "emulate", "--stdio"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        timeout=60,
        preexec_fn=lambda: os.close(closed),
    )
    name = ("stdin", "stdout")[closed]
    assert res.returncode == 2, res.stderr
    assert (
        res.stderr.strip() == f"wmrtrack emulate: error: --stdio needs an open {name}; it is closed"
    )


@pytest.mark.parametrize("where", ["/dev/full", "closed"])
@pytest.mark.parametrize(
    "argv",
    [
        ["config", "show"],
        ["detect", "--calib", str(EXAMPLE / "calibration.yaml"), str(EXAMPLE / "survey.jpg")],
    ],
    ids=lambda argv: argv[0],
)
def test_a_standard_output_that_cannot_be_written_is_one_line(where: str, argv: list[str]) -> None:
    """`wmrtrack config show > /dev/full` (a full disk) or `>&-`: an OSError or
    AttributeError traceback before; the data is not lost silently either (exit 2)."""
    with open("/dev/full", "w") as full:
        res = subprocess.run(
            [sys.executable, "-m", "wmrtrack.app.cli", *argv],
            stdin=subprocess.DEVNULL,
            stdout=full if where == "/dev/full" else subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            preexec_fn=None if where == "/dev/full" else (lambda: os.close(1)),
        )
    reason = "No space left on device" if where == "/dev/full" else "it is closed"
    lines = [ln for ln in res.stderr.splitlines() if not ln.startswith("wmrtrack detect: ")]
    assert res.returncode == 2, res.stderr
    assert lines == [f"wmrtrack: error: cannot write the standard output: {reason}"], res.stderr


BIG = "9" * 5000  # int() refuses more than 4300 digits: a ValueError inside tomllib


@pytest.mark.parametrize("where", ["--set", "--config", "sweep spec", "scenario", "option"])
def test_an_integer_of_thousands_of_digits_is_one_line(where: str, tmp_path: Path, capsys):
    """tomllib raised int()'s ValueError (not a TOMLDecodeError) out of every TOML loader."""
    toml = tmp_path / "x.toml"
    if where == "--set":
        argv, needles = ["config", "show", "--set", f"gains.k1={BIG}"], ["gains.k1: expected"]
    elif where == "--config":
        toml.write_text(f"[gains]\nk1 = {BIG}\n")
        argv, needles = ["config", "show", "--config", str(toml)], [str(toml), "4300 digits"]
    elif where == "sweep spec":
        toml.write_text(f'seeds = [{BIG}]\n[grid]\n"gains.k2" = [1.0]\n')
        argv = ["sweep", str(toml), "--out", str(tmp_path / "o")]
        needles = [str(toml), "4300 digits"]
    elif where == "scenario":
        toml.write_text(SCENARIO.replace("duration_s = 20.0", f"duration_s = {BIG}"))
        argv = ["sim", "--scenario", str(toml), "--out", str(tmp_path / "o")]
        needles = [str(toml), "4300 digits"]
    else:
        argv, needles = ["sim", "--seed", BIG, "--out", str(tmp_path / "o")], ["--seed", "…"]
    line = _refused(capsys, argv, *needles)
    assert len(line) < 300
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["detect", "print", "replay"])
def test_a_file_name_that_is_not_utf8_is_refused_not_a_crash(command: str, tmp_path: Path) -> None:
    """OpenCV's binding segfaults on such a path (imread, imwrite, VideoCapture): exit -11,
    no message, nothing cleaned up. A subprocess: a crash must not take the test run along."""
    name = b"\xff\xfe"
    image = os.path.join(os.fsencode(tmp_path), name + b".jpg")
    shutil.copyfile(EXAMPLE / "frames" / "000005.jpg", image)
    calib = os.fsencode(EXAMPLE / "calibration.yaml")
    argv = {
        "detect": [b"detect", b"--calib", calib, image],
        "print": [
            b"print",
            b"marker",
            b"--out",
            os.path.join(os.fsencode(tmp_path), name + b".png"),
        ],
        "replay": [b"replay", image, b"--calib", calib, b"--out", os.fsencode(tmp_path / "o")],
    }[command]
    res = subprocess.run(
        [os.fsencode(sys.executable), b"-m", b"wmrtrack.app.cli", *argv],
        capture_output=True,
        timeout=60,
    )
    err = res.stderr.decode("utf-8", "replace").strip()
    assert res.returncode == 2, err
    assert len(err.splitlines()) == 1 and "is not valid UTF-8" in err and "\\xff\\xfe" in err
    assert sorted(os.listdir(os.fsencode(tmp_path))) == [name + b".jpg"]


def test_single_file_outputs_work_in_a_folder_whose_name_is_not_utf8(tmp_path: Path) -> None:
    """The temporary of a single-file output (an image, the recording's calibration.yaml)
    keeps the path's relative form: an absolute one through such a folder crashes OpenCV
    (SIGSEGV); `sim --record` died so at its calibration file."""
    cwd = os.path.join(os.fsencode(tmp_path), b"\xf7")
    os.mkdir(cwd)
    for argv in (
        [b"print", b"marker", b"--out", b"m.png"],
        [
            b"detect",
            b"--calib",
            os.fsencode(EXAMPLE / "calibration.yaml"),
            b"--overlay",
            b"o.png",
            os.fsencode(EXAMPLE / "frames" / "000005.jpg"),
        ],
        [b"sim", b"--seconds", b"1", b"--quiet", b"--no-plots", b"--out", b"o", b"--record", b"r"],
    ):
        res = subprocess.run(
            [os.fsencode(sys.executable), b"-m", b"wmrtrack.app.cli", *argv],
            cwd=cwd,
            capture_output=True,
            timeout=60,
        )
        assert res.returncode == 0, res.stderr
    assert sorted(os.listdir(cwd)) == [b"m.png", b"o", b"o.png", b"r"]
    assert (Path(os.fsdecode(cwd)) / "r" / "calibration.yaml").is_file()


def _without_room(limit_bytes: int) -> Callable[[], None]:
    """A child's set-up: no file may grow past ``limit_bytes`` (EFBIG, as a full disk's
    ENOSPC: the same failed write, where no mount is needed)."""

    def setup() -> None:
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return setup


@pytest.mark.parametrize("record", [False, True], ids=["out", "out-and-record"])
def test_a_full_disk_is_one_line_exit_2_and_nothing_half_written(
    record: bool, tmp_path: Path
) -> None:
    """`sim` whose recording.rrd (or, recording too, log.csv and the frames) cannot grow:
    it hung for ever in rerun's disconnect (ignoring Ctrl-C), or printed a traceback and
    aborted. Now: the command's one line, exit 2, the output folder not left behind."""
    args = ["sim", "--seconds", "2", "--no-plots", "--quiet", "--out", str(tmp_path / "o")]
    if record:
        args += ["--record", str(tmp_path / "r")]
    proc = subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", *args],
        preexec_fn=_without_room(300_000),
        capture_output=True,
        text=True,
        timeout=120,
    )
    ours = [line for line in proc.stderr.splitlines() if line.startswith("wmrtrack")]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "terminate called" not in proc.stderr
    assert len(ours) == 1, proc.stderr
    assert "File too large" in ours[0] or "could not be written in full" in ours[0]
    assert not (tmp_path / "o").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".o.")]
