"""The firmware tests' common ground: build firmware/ once, or say why it cannot be here.

On a machine without the ARM toolchain or QEMU the firmware tests skip with the reason;
in CI (``WMR_REQUIRE_FIRMWARE=1``, set by .ci/run, which installs both) a missing tool is a
failure instead, so CI can never pass by skipping them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware"
BUILD = FIRMWARE / "build"
TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm", "make")
_built: list[str] = []


def missing_tools() -> str:
    gone = [t for t in TOOLS if shutil.which(t) is None]
    return f"not installed: {', '.join(gone)} (.ci/run installs them)" if gone else ""


def require_firmware() -> Path:
    """Build firmware/ (once a session) and return its build folder; skip (or fail in CI)
    when the tools are missing."""
    why = missing_tools()
    if why:
        if os.environ.get("WMR_REQUIRE_FIRMWARE"):
            pytest.fail(f"firmware tests required here but {why}")
        pytest.skip(why)
    if not _built:
        res = subprocess.run(
            ["make", "-C", str(FIRMWARE), "-s"], capture_output=True, text=True, timeout=300
        )
        assert res.returncode == 0, res.stdout + res.stderr
        _built.append(res.stdout)
    return BUILD


def size_report() -> str:
    """What `make` printed: arm-none-eabi-size of sim.elf and board.elf."""
    return _built[0] if _built else ""
