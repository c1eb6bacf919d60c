"""No command loses data: every case of issue 10's "Losing data", through the real CLI.

Each refusal is checked the same way: the exit code, one line on stderr, and every file of
the input folder byte-identical afterwards (hashed before and after). Output folders are
written whole (app/outputs.py): a second run replaces an earlier output, never mixes with
it, and an interrupted run leaves the earlier output as it was.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.outputs import MARKER_FILE

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "data" / "example-run"
SIM = ["sim", "--camera", "none", "--seconds", "0.5", "--no-plots", "--quiet"]
CHARUCO = ["--board", "charuco", "--squares-x", "7", "--squares-y", "5"]
CHARUCO += ["--square", "0.04", "--marker", "0.03", "--dict", "DICT_5X5_100"]


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` (hidden ones too): a file's sha256, a link's target."""
    state = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        if path.is_symlink():
            state[rel] = "link -> " + os.readlink(path)
        elif path.is_file():
            state[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
        elif path.is_dir():
            state[rel] = "folder"
        else:
            state[rel] = "special"
    return state


def refused(capsys, argv: list[str], code: int, message: str) -> str:
    """Run the CLI in-process; assert the exit code and one error line holding ``message``."""
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"wmrtrack {argv[0]}: error: ") and message in err, err
    return err


def no_temporaries(parent: Path) -> None:
    left = [p.name for p in parent.iterdir() if ".wmrtrack-tmp-" in p.name or "-old-" in p.name]
    assert not left, left


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    """A copy of the example recording (so that a failure could never damage the repo's)."""
    rec = tmp_path / "rec"
    shutil.copytree(EXAMPLE, rec)
    return rec


@pytest.fixture
def image(tmp_path: Path) -> Path:
    """A camera image with its calibration, in a folder of their own."""
    folder = tmp_path / "input"
    folder.mkdir()
    frame = sorted((EXAMPLE / "frames").iterdir())[0]
    shutil.copy(frame, folder / f"frame{frame.suffix}")
    shutil.copy(EXAMPLE / "calibration.yaml", folder / "calibration.yaml")
    return folder / f"frame{frame.suffix}"


# ------------------------------------------------------------------ output folders


def test_the_readme_first_command_runs_twice_into_the_same_folder(tmp_path: Path) -> None:
    out = tmp_path / "out" / "sim"
    assert main([*SIM, "--out", str(out)]) == 0
    first = json.loads((out / "summary.json").read_text())
    assert main([*SIM, "--out", str(out), "--seed", "7"]) == 0
    assert json.loads((out / "summary.json").read_text())["seed"] == 7 != first["seed"]
    marker = json.loads((out / MARKER_FILE).read_text())
    assert marker["command"] == "sim" and marker["complete"] is True
    assert set(marker["files"]) == {p.name for p in out.iterdir()} - {MARKER_FILE}
    no_temporaries(out.parent)


def test_no_plots_after_plots_leaves_no_old_plots(tmp_path: Path) -> None:
    out = tmp_path / "o"
    plots = [a for a in SIM if a != "--no-plots"]
    assert main([*plots, "--out", str(out)]) == 0
    assert (out / "plots" / "fig9_xy.png").is_file()
    assert main([*SIM, "--out", str(out)]) == 0
    assert not (out / "plots").exists()
    assert {p.name for p in out.iterdir()} == {
        MARKER_FILE,
        "summary.json",
        "log.csv",
        "recording.rrd",
    }


def test_a_foreign_non_empty_folder_is_refused_and_untouched(tmp_path: Path, capsys) -> None:
    out = tmp_path / "mine"
    (out / "sub").mkdir(parents=True)
    (out / "thesis.tex").write_text("months of work\n")
    (out / "sub" / "data.bin").write_bytes(bytes(range(256)))
    before = snapshot(tmp_path)
    refused(capsys, [*SIM, "--out", str(out)], 2, "holds no earlier wmrtrack output")
    assert snapshot(tmp_path) == before


def test_an_earlier_output_with_a_file_added_is_refused_and_untouched(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    assert main([*SIM, "--out", str(out)]) == 0
    (out / "notes.txt").write_text("the run where the left wheel slipped\n")
    before = snapshot(tmp_path)
    refused(capsys, [*SIM, "--out", str(out)], 2, "did not write there (notes.txt)")
    assert snapshot(tmp_path) == before


def test_an_out_that_is_a_file_is_refused_and_untouched(tmp_path: Path, capsys) -> None:
    (tmp_path / "out").write_text("not a folder\n")
    before = snapshot(tmp_path)
    refused(capsys, [*SIM, "--out", str(tmp_path / "out")], 2, "is not a folder")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("out", ["/proc/x", "/proc/x/y"])
def test_an_out_that_cannot_be_written_is_one_line(capsys, out: str) -> None:
    refused(capsys, [*SIM, "--out", out], 2, f"cannot write the output folder {out}")


# ------------------------------------------------------------------ replay


@pytest.mark.parametrize(
    ("out", "message"),
    [
        ("rec", "is the recording being replayed"),
        ("rec/out", "lies inside the recording being replayed"),
        (".", "lies inside --out"),
    ],
)
def test_replay_out_overlapping_the_recording_is_refused(
    tmp_path: Path, recording: Path, capsys, out: str, message: str
) -> None:
    before = snapshot(recording)
    refused(capsys, ["replay", str(recording), "--out", str(tmp_path / out)], 2, message)
    assert snapshot(recording) == before


def test_an_interrupted_replay_leaves_the_earlier_output_as_it_was(
    tmp_path: Path, recording: Path, capsys, monkeypatch
) -> None:
    out = tmp_path / "replayed"
    argv = ["replay", str(recording), "--out", str(out), "--quiet", "--no-plots"]
    assert main(argv) == 0
    before, rec_before = snapshot(out), snapshot(recording)
    import wmrtrack.app.commands.replay as cmd

    real = cmd.replay

    def interrupted(*args, **kw):
        def progress(done: int, total: int) -> None:
            if done >= 5:  # a few rows of the new log.csv are written by now
                raise KeyboardInterrupt

        return real(*args, **{**kw, "progress": progress})

    monkeypatch.setattr(cmd, "replay", interrupted)
    assert main(argv) == 130
    assert snapshot(out) == before  # not a new log.csv beside the old summary.json
    assert snapshot(recording) == rec_before
    no_temporaries(tmp_path)


# ------------------------------------------------------------------ recordings


def test_sim_out_and_record_the_same_folder_is_refused(tmp_path: Path, capsys) -> None:
    x = tmp_path / "x"
    argv = ["sim", "--seconds", "0.5", "--out", str(x), "--record", str(x), "--quiet"]
    refused(capsys, argv, 2, "is the --record folder")
    assert not x.exists()


def test_sim_record_inside_out_is_refused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "o"
    assert main([*SIM, "--out", str(out)]) == 0
    before = snapshot(tmp_path)
    argv = ["sim", "--seconds", "0.5", "--out", str(out), "--record", str(out / "rec")]
    refused(capsys, [*argv, "--quiet"], 2, "lies inside --out")
    assert snapshot(tmp_path) == before


def test_record_into_a_non_empty_folder_is_refused_and_untouched(tmp_path, capsys) -> None:
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "calibration.yaml").write_text("%YAML:1.0\nmy: camera\n")  # a recording's name
    before = snapshot(tmp_path)
    argv = ["sim", "--seconds", "0.5", "--out", str(tmp_path / "o"), "--record", str(rec)]
    refused(capsys, [*argv, "--quiet"], 2, "is not empty")
    assert snapshot(tmp_path) == before
    no_temporaries(tmp_path)


# ------------------------------------------------------------------ files


def test_detect_overlay_onto_the_input_image_is_refused(image: Path, capsys) -> None:
    before = snapshot(image.parent)
    calib = str(image.parent / "calibration.yaml")
    refused(
        capsys,
        ["detect", "--calib", calib, "--overlay", str(image), str(image)],
        2,
        "is the input image",
    )
    os.link(image, image.parent / "hardlink.jpg")  # the same file under another name
    before["hardlink.jpg"] = before[image.name]
    refused(
        capsys,
        ["detect", "--calib", calib, "--overlay", str(image.parent / "hardlink.jpg"), str(image)],
        2,
        "is the input image",
    )
    refused(
        capsys,
        ["detect", "--calib", calib, "--overlay", calib, str(image)],
        2,
        "is the --calib file",
    )
    assert snapshot(image.parent) == before


@pytest.mark.parametrize(
    ("overlay", "message"),
    [
        ("/nonexistent/dir/x.png", "no folder /nonexistent/dir"),
        ("/proc/x.png", "cannot write in /proc"),
        ("overlay.unknown", "not an image file name"),
    ],
)
def test_detect_overlay_that_cannot_be_written_is_one_line(
    image: Path, capsys, overlay: str, message: str
) -> None:
    before = snapshot(image.parent)
    calib = str(image.parent / "calibration.yaml")
    refused(capsys, ["detect", "--calib", calib, "--overlay", overlay, str(image)], 2, message)
    assert snapshot(image.parent) == before


def test_detect_overlay_elsewhere_is_written(image: Path, tmp_path: Path, capsys) -> None:
    before = snapshot(image.parent)
    overlay = tmp_path / "overlay.png"
    calib = str(image.parent / "calibration.yaml")
    assert main(["detect", "--calib", calib, "--overlay", str(overlay), str(image)]) in (0, 3)
    assert overlay.stat().st_size > 0
    assert snapshot(image.parent) == before


def test_calibrate_intrinsics_out_onto_an_input_view_is_refused(image: Path, capsys) -> None:
    views = [image.parent / f"view_{i:03d}.png" for i in range(3)]
    for v in views:
        shutil.copy(image, v)
    before = snapshot(image.parent)
    argv = ["calibrate", "intrinsics", *CHARUCO, "--out", str(views[1]), *map(str, views)]
    refused(capsys, argv, 2, "is an input view")
    assert snapshot(image.parent) == before


def test_calibrate_intrinsics_out_in_a_missing_folder_is_one_line(image: Path, capsys) -> None:
    argv = ["calibrate", "intrinsics", *CHARUCO, "--out", "/nonexistent/dir/c.yaml", str(image)]
    refused(capsys, argv, 2, "no folder /nonexistent/dir")


def test_calibrate_floor_out_onto_its_inputs_is_refused(image: Path, capsys) -> None:
    calib = image.parent / "calibration.yaml"
    before = snapshot(image.parent)
    base = ["calibrate", "floor", *CHARUCO, "--intrinsics", str(calib)]
    refused(capsys, [*base, "--out", str(calib), str(image)], 2, "is the --intrinsics file")
    refused(capsys, [*base, "--out", str(image), str(image)], 2, "is the input image")
    assert snapshot(image.parent) == before


def test_calibrate_capture_refuses_earlier_views_and_appends_after_them(
    tmp_path: Path, capsys
) -> None:
    views = tmp_path / "views"
    views.mkdir()
    blank = np.full((720, 1280, 3), 128, np.uint8)
    import cv2

    for n in (0, 7):  # earlier views, with a gap in the numbering
        cv2.imwrite(str(views / f"view_{n:03d}.png"), blank)
    before = snapshot(views)
    argv = ["calibrate", "capture", "--camera", "synthetic", "--out", str(views), *CHARUCO]
    refused(capsys, [*argv, "--views", "2"], 2, "holds 2 earlier view(s); add --append")
    assert snapshot(views) == before
    # --max-frames 2: two new poses, before capture would go on to complete its grid
    assert main([*argv, "--views", "2", "--append", "--max-frames", "2"]) == 0
    after = snapshot(views)
    assert {k: after[k] for k in before} == before
    assert sorted(after) == ["view_000.png", "view_007.png", "view_008.png", "view_009.png"]


# ------------------------------------------------------------------ emulator paths


def _emulate(*args: str) -> subprocess.CompletedProcess:
    # a subprocess with a timeout: an emulator that wrongly starts would serve forever
    return subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", "emulate", "--pty", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def _assert_refused(proc: subprocess.CompletedProcess, message: str) -> None:
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and message in err, err


@pytest.mark.parametrize("kind", ["file", "folder", "symlink to a file"])
def test_emulate_link_never_replaces_anything_but_a_pty_link(tmp_path: Path, kind: str) -> None:
    target = tmp_path / "important.txt"
    target.write_text("keep me\n")
    link = tmp_path / "link"
    if kind == "file":
        link.write_text("a regular file\n")
    elif kind == "folder":
        link.mkdir()
        (link / "inside").write_text("x\n")
    else:
        link.symlink_to(target)
    before = snapshot(tmp_path)
    _assert_refused(_emulate("--link", str(link)), "it is not replaced")
    assert snapshot(tmp_path) == before


def test_emulate_link_in_a_missing_folder_is_one_line() -> None:
    _assert_refused(_emulate("--link", "/nonexistent/dir/link"), "no folder /nonexistent/dir")


def test_emulate_link_with_a_name_too_long_is_bad_input(tmp_path: Path) -> None:
    """lexists() said False for it and the symlink failed later, reported as "cannot create
    the pseudo-terminal" with exit 4 (hardware not reachable)."""
    _assert_refused(_emulate("--link", str(tmp_path / ("l" * 300))), "File name too long")
    assert list(tmp_path.iterdir()) == []


def test_emulate_replaces_a_stale_pty_link_and_removes_only_its_own(tmp_path: Path) -> None:
    from wmrtrack.control.types import Pose
    from wmrtrack.drivers.sim.board_server import BoardServer
    from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant

    link = tmp_path / "usb-board"
    link.symlink_to("/dev/pts/99999")  # left behind by an emulator that was killed
    server = BoardServer(RobotPlant(PlantConfig(), Pose(0.0, 0.0, 0.0)), link_path=str(link))
    server.start()
    try:
        assert os.readlink(link) == server.device_path
        link.unlink()
        link.write_text("a file someone put here meanwhile\n")
    finally:
        server.stop()  # removes its link only if it still is its link
    assert link.read_text() == "a file someone put here meanwhile\n"


def test_emulate_pose_socket_onto_a_file_is_refused(tmp_path: Path) -> None:
    sock = tmp_path / "pose.sock"
    sock.write_text("not a socket\n")
    before = snapshot(tmp_path)
    _assert_refused(_emulate("--pose-socket", str(sock)), "is not a socket")
    assert snapshot(tmp_path) == before


def test_run_pose_socket_onto_a_file_is_refused(tmp_path: Path, capsys) -> None:
    sock = tmp_path / "pose.sock"
    sock.write_text("not a socket\n")
    before = snapshot(tmp_path)
    argv = ["run", "--camera", "synthetic", "--port", "/dev/nonexistent", "--pose-socket"]
    refused(capsys, [*argv, str(sock), "--out", str(tmp_path / "o")], 2, "is not a socket")
    assert snapshot(tmp_path) == before


def test_a_pose_socket_path_too_long_for_a_unix_socket_is_refused(tmp_path: Path, capsys) -> None:
    """sun_path holds 107 bytes: the emulator served on and published into the void (its
    sendto errors are dropped by design), the synthetic camera never saw the robot."""
    sock = tmp_path / ("p" * 120)
    _assert_refused(_emulate("--pose-socket", str(sock)), "a UNIX socket path has at most 107")
    argv = ["run", "--camera", "synthetic", "--port", "/dev/nonexistent", "--pose-socket"]
    refused(capsys, [*argv, str(sock), "--out", str(tmp_path / "o")], 2, "at most 107")
    assert list(tmp_path.iterdir()) == []


def test_the_pose_subscriber_replaces_a_stale_socket_only(tmp_path: Path) -> None:
    from wmrtrack.drivers.sim.pose_channel import PoseChannelError, PoseSubscriber

    path = tmp_path / "pose.sock"
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    stale.bind(str(path))  # an earlier subscriber that died without unlinking
    stale.close()
    sub = PoseSubscriber(str(path))
    sub.close()
    assert not path.exists()
    path.write_text("data\n")
    with pytest.raises(PoseChannelError, match="not a socket"):
        PoseSubscriber(str(path))
    assert path.read_text() == "data\n"


# ------------------------------------------------------------------ the live run


def test_a_live_run_that_fails_before_driving_leaves_out_as_it_was(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    assert main([*SIM, "--out", str(out)]) == 0
    before = snapshot(tmp_path)
    argv = ["run", "--camera", "synthetic", "--port", "/dev/nonexistent"]
    argv += ["--pose-socket", str(tmp_path / "s"), "--out", str(out)]
    refused(capsys, argv, 4, "no such serial port")
    assert snapshot(tmp_path) == before
    no_temporaries(tmp_path)


def test_a_live_run_that_fails_while_driving_keeps_its_partial_outputs(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    """The run's log.csv is the only record of what the robot did: a failure after the
    robot has driven still publishes it in OUT (marked incomplete), replacing the earlier
    output whole."""
    from wmrtrack.app.config import load_config
    from wmrtrack.app.errors import UserError
    from wmrtrack.app.live import LiveRunner
    from wmrtrack.app.sim.scenario import load_scenario
    from wmrtrack.drivers.sim.board_server import BoardServer
    from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
    from wmrtrack.drivers.sim.pose_channel import PosePublisher

    out = tmp_path / "o"
    assert main([*SIM, "--out", str(out)]) == 0  # an earlier output, to be replaced whole
    start = load_scenario("paper").start_pose(load_config().robot.point_offset_m)
    plant = RobotPlant(PlantConfig(), start)
    sock = str(tmp_path / "pose.sock")
    pub = PosePublisher(sock)
    real_run = LiveRunner.run

    def run_then_fail(self, seconds):
        real_run(self, seconds)
        raise UserError("the serial port vanished", 4)  # say, a USB cable pulled at the end

    monkeypatch.setattr(LiveRunner, "run", run_then_fail)
    server = BoardServer(plant, on_advance=lambda t, p: pub.publish(t, p.pose, p.twist)).start()
    try:
        argv = ["run", "--camera", "synthetic", "--port", server.path, "--pose-socket", sock]
        argv += ["--seconds", "1", "--out", str(out), "--quiet"]
        # relaxed safety times, as in test_end_to_end: this test is about the outputs
        argv += ["--set", "synthetic.motion_blur=false", "--set", "safety.telemetry_stale_s=0.25"]
        argv += ["--set", "safety.command_lag_s=0.25"]
        argv += ["--set", "safety.camera_stall_periods=10.0"]
        refused(capsys, argv, 4, f"the serial port vanished; the partial outputs are in {out}")
    finally:
        server.stop()
        pub.close()
    marker = json.loads((out / MARKER_FILE).read_text())
    assert marker["command"] == "run" and marker["complete"] is False
    assert "the serial port vanished" in marker["ended"]
    assert not (out / "summary.json").exists()  # the sim's earlier one is gone, not mixed
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) > 10  # ≈ 200 ticks in 1 s, written during the run
    no_temporaries(tmp_path)


def test_run_record_into_a_non_empty_folder_is_refused_before_the_board(tmp_path, capsys) -> None:
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "log.csv").write_text("t_s\n0.0\n")  # a name a recording writes
    before = snapshot(tmp_path)
    argv = ["run", "--camera", "synthetic", "--port", "/dev/nonexistent", "--record", str(rec)]
    refused(capsys, [*argv, "--out", str(tmp_path / "o")], 2, "is not empty")
    assert snapshot(tmp_path) == before


def test_sigterm_during_a_sim_leaves_no_temporary_folder(tmp_path) -> None:
    """SIGTERM unwinds like Ctrl-C: the half-written output folder is removed, the earlier
    output stays whole, exit 143 with one line."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    base = [sys.executable, "-m", "wmrtrack.app.cli", "sim", "--camera", "none", "--quiet"]
    first = subprocess.run(
        [*base, "--seconds", "0.5", "--no-plots", "--out", str(out)], timeout=120
    )
    assert first.returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    proc = subprocess.Popen(
        [*base, "--seconds", "600", "--out", str(out)], stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".out.wmrtrack-tmp-*")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob(".out.wmrtrack-tmp-*")), "the run never started writing"
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["wmrtrack sim: terminated"]
    assert not list(tmp_path.glob(".out.wmrtrack-*"))
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


@pytest.mark.parametrize("command", ["print", "detect"])
def test_an_interrupted_image_write_leaves_the_earlier_file(
    command: str, tmp_path: Path, monkeypatch
) -> None:
    """print --out and detect --overlay are written whole: Ctrl-C in the middle of the
    encode (a 2400 dpi board takes 9 s) leaves the earlier file, not half of a new one."""
    import cv2

    out = tmp_path / "picture.png"
    out.write_bytes(b"the earlier picture")
    real_imwrite = cv2.imwrite

    def interrupted(name: str, image: np.ndarray, *args) -> bool:
        assert real_imwrite(name, image, *args)
        with open(name, "r+b") as fh:
            fh.truncate(os.path.getsize(name) // 2)  # the encoder got half-way
        raise KeyboardInterrupt

    monkeypatch.setattr(cv2, "imwrite", interrupted)
    image = str(EXAMPLE / "frames" / "000005.jpg")
    calib = str(EXAMPLE / "calibration.yaml")
    argv = {
        "print": ["print", "marker", "--out", str(out)],
        "detect": ["detect", "--calib", calib, "--overlay", str(out), image],
    }[command]
    assert main(argv) == 130
    assert out.read_bytes() == b"the earlier picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["picture.png"]
    monkeypatch.setattr(cv2, "imwrite", real_imwrite)
    assert main(argv) == 0
    assert cv2.imread(str(out)) is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["picture.png"]


@pytest.mark.parametrize("kind", ["fifo", "symlink to a fifo"])
@pytest.mark.parametrize("command", ["print", "detect"])
def test_a_file_output_onto_a_fifo_is_refused(command: str, kind: str, tmp_path: Path, capsys):
    """Renaming the finished file over it would delete the FIFO (or, through a symlink to
    /dev/null, the device, as root); writing into it would block. Refused before any work,
    the FIFO left in place."""
    fifo = tmp_path / "pipe.png"
    os.mkfifo(fifo)
    out = fifo if kind == "fifo" else tmp_path / "link.png"
    if kind != "fifo":
        out.symlink_to(fifo)
    argv = {
        "print": ["print", "marker", "--out", str(out)],
        "detect": [
            "detect",
            "--calib",
            str(EXAMPLE / "calibration.yaml"),
            "--overlay",
            str(out),
            str(EXAMPLE / "frames" / "000005.jpg"),
        ],
    }[command]

    def _hung(signum, frame):
        raise TimeoutError("the command opened the FIFO and waited for a reader")

    old = signal.signal(signal.SIGALRM, _hung)
    signal.alarm(60)
    try:
        refused(capsys, argv, 2, "exists and is not a regular file")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert fifo.is_fifo()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({fifo.name, out.name})


def test_a_file_output_through_a_symlink_writes_its_target(tmp_path: Path) -> None:
    target = tmp_path / "real.png"
    link = tmp_path / "link.png"
    link.symlink_to(target.name)
    assert main(["print", "marker", "--out", str(link)]) == 0
    assert link.is_symlink() and target.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.png", "real.png"]
