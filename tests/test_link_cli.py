"""`wmrtrack emulate` and `wmrtrack link-check`, end to end and on bad input."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import pytest

from wmrtrack.app.cli import main


def test_link_check_against_emulate_in_another_process(capsys, tmp_path) -> None:
    link = str(tmp_path / "usb-emulated-if00")
    cmd = [sys.executable, "-m", "wmrtrack.app.cli", "emulate", "--pty", "--link", link]
    emu = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        path = emu.stdout.readline().strip()
        assert path == link and os.path.islink(path)
        assert main(["link-check", "--port", path, "--seconds", "0.5"]) == 0
        out = capsys.readouterr().out
        assert "protocol    v1" in out and "firmware    0.1.0" in out
        rate = float(re.search(r"^telemetry +([\d.]+) Hz", out, re.M).group(1))
        # the emulated board (a Python process, not real-time) skips a period it is late for
        # rather than send a burst (emulated_board: "no burst"), so on a slow machine it sends
        # fewer than its 200 Hz: 187.1 Hz in a fresh-clone CI whose suite ran 20 % slower
        # than usual. Fewer, never more: a count that is off by a factor is outside
        assert 0.85 * 200.0 <= rate <= 1.05 * 200.0
        p50 = float(re.search(r"^rtt +p50 ([\d.]+) ms", out, re.M).group(1))
        assert 0.0 < p50 < 20.0  # [ms]
        assert "DISARMED" in out  # link-check arms nothing
    finally:
        emu.send_signal(signal.SIGTERM)
        _, err = emu.communicate(timeout=5)
    assert emu.returncode == 0 and "stopped; state DISARMED" in err


@pytest.mark.parametrize(
    ("argv", "code", "message"),
    [
        (["link-check", "--port", "/dev/does-not-exist"], 4, "no such port"),
        # what cannot be a serial port is the user's mistake (exit 2), not a board that is
        # away (4, as they were)
        (["link-check", "--port", "/dev/null"], 2, "/dev/null is not a serial port"),
        (["link-check", "--port", "/"], 2, "/ is a folder, not a serial port"),
        (["link-check", "--port", __file__], 2, "is not a serial port (not a character"),
        (
            ["run", "--camera", "synthetic", "--port", "/dev/null"],
            2,
            "/dev/null is not a serial port",
        ),
        (
            ["link-check", "--port", "/dev/null", "--seconds", "0"],
            2,
            "--seconds: 0 is out of range",
        ),
        (["emulate", "--stdio", "--link", "/tmp/x"], 2, "--link needs a pty"),
        (["emulate", "--watchdog-ms", "-5"], 2, "--watchdog-ms: -5 is out of range"),
    ],
)
def test_bad_input_is_one_line_and_an_exit_code(capsys, argv, code, message) -> None:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_link_check_on_a_silent_port_reports_unreachable(capsys) -> None:
    master, slave = os.openpty()  # a port that exists but never answers
    try:
        assert main(["link-check", "--port", os.ttyname(slave), "--seconds", "0.2"]) == 4
    finally:
        os.close(master)
        os.close(slave)
    assert "no HELLO_ACK" in capsys.readouterr().err
