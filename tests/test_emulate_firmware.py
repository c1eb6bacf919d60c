"""`wmrtrack emulate --firmware`: the pty printed like `emulate --pty`, a clean end of QEMU
on SIGTERM and Ctrl-C, and one-line errors for what cannot work."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from firmware_build import require_firmware

CLI = [sys.executable, "-m", "wmrtrack.app.cli"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_emulate_firmware_prints_its_pty_and_ends_qemu_by_quit(sig) -> None:
    require_firmware()
    emu = subprocess.Popen(
        [*CLI, "emulate", "--firmware"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        port = emu.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), emu.stderr.read()
        check = subprocess.run(
            [*CLI, "link-check", "--port", port, "--seconds", "0.3"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert check.returncode == 0 and "board id 0x574d5202" in check.stdout, check.stderr
    finally:
        emu.send_signal(sig)
        # a signal only sets a flag the main loop sees within 50 ms; QEMU's quit, then its
        # SIGTERM and SIGKILL fallbacks take up to 5 s, longer with both cores busy
        _, err = emu.communicate(timeout=30)
    assert emu.returncode == 0, err
    assert "QEMU ended by quit" in err and "Traceback" not in err
    deadline = time.monotonic() + 2.0
    while os.path.exists(port) and time.monotonic() < deadline:
        time.sleep(0.05)  # QEMU's pty goes with QEMU
    assert not os.path.exists(port)


@pytest.mark.parametrize(
    ("args", "code", "text"),
    [
        # the user's file: bad input (it was exit 4, "hardware not reachable")
        (["--firmware", "/nonexistent/fw.elf"], 2, "--firmware /nonexistent/fw.elf: no such file"),
        (["--firmware", "--stdio"], 2, "drop --stdio"),
        (["--firmware", "--seed", "3"], 2, "option of the Python board"),
    ],
)
def test_emulate_firmware_refuses_in_one_line(args, code, text) -> None:
    res = subprocess.run([*CLI, "emulate", *args], capture_output=True, text=True, timeout=30)
    assert res.returncode == code and text in res.stderr, res.stderr
    assert res.stderr.count("\n") == 1


def test_emulate_firmware_refuses_an_image_that_is_not_an_elf(tmp_path) -> None:
    """QEMU loaded it, failed and dropped its QMP socket mid-handshake: a
    ConnectionResetError traceback. Now one line before QEMU starts, and exit 2: the
    user's file is bad input, not a board that is away (it was exit 4)."""
    require_firmware()
    image = tmp_path / "fw.elf"
    image.write_bytes(os.urandom(2000).replace(b"\x7fELF", b"") or b"x")
    res = subprocess.run(
        [*CLI, "emulate", "--firmware", str(image)], capture_output=True, text=True, timeout=30
    )
    assert res.returncode == 2 and "not an ELF file" in res.stderr, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
