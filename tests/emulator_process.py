"""`wmrtrack emulate` in its own process, as a user starts it, for the tests that run
`wmrtrack run` against it."""

from __future__ import annotations

import subprocess
import sys


def start_emulate(*args: str) -> tuple[subprocess.Popen, str]:
    """`wmrtrack emulate ARGS`; the process and the pty it prints on its first line."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "wmrtrack.app.cli", "emulate", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    port = emu.stdout.readline().strip()
    if not port.startswith("/dev/"):
        emu.kill()
        raise AssertionError(f"emulate printed no pty: {emu.communicate()[1]}")
    return emu, port
