"""The C codec (firmware/wmr_link.c) against the same vectors as the Python codec."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import protocol_vectors
import pytest

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware"
GCC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(GCC is None, reason="gcc not installed: cannot build the C codec")


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("wmr_link") / "test_wmr_link"
    # the flags a firmware build would want warnings-clean
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow"]
    sources = [str(FIRMWARE / "wmr_link.c"), str(FIRMWARE / "test_wmr_link.c")]
    subprocess.run([GCC, *flags, "-o", str(exe), *sources], check=True, capture_output=True)
    return exe


def run(harness: Path, lines: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(harness)], input=lines, capture_output=True, text=True, timeout=60)


def test_c_codec_passes_every_shared_vector(harness: Path) -> None:
    vectors = json.loads(protocol_vectors.PATH.read_text())
    res = run(harness, protocol_vectors.to_lines(vectors))
    assert res.returncode == 0, res.stdout + res.stderr
    n_checks = int(res.stdout.split()[-4])
    assert n_checks >= sum(len(v) for v in vectors.values())


@pytest.mark.parametrize(
    "bad_line",
    [
        "crc 313233343536373839 29b0",  # wrong check value
        "cobs 11220033 0311220234",
        "stream 00010100 0 1 6 0 -",  # an empty-frame block is not a frame
    ],
)
def test_harness_fails_on_a_wrong_vector(harness: Path, bad_line: str) -> None:
    res = run(harness, bad_line + "\n")
    assert res.returncode == 1 and "FAIL" in res.stdout


def test_codec_source_uses_no_heap_and_no_stdio() -> None:
    text = (FIRMWARE / "wmr_link.c").read_text() + (FIRMWARE / "wmr_link.h").read_text()
    for banned in ("malloc", "calloc", "realloc", "free(", "printf", "<stdio.h>", "<stdlib.h>"):
        assert banned not in text, banned
