"""The Python codec reproduces every committed vector (the contract with the C codec)."""

from __future__ import annotations

import json

import protocol_vectors
import pytest

COMMITTED = json.loads(protocol_vectors.PATH.read_text())
BUILT = protocol_vectors.build()


@pytest.mark.parametrize("kind", ["crc", "cobs", "frame", "stream", "torque", "telemetry"])
def test_python_codec_reproduces_the_committed_vectors(kind: str) -> None:
    assert COMMITTED[kind], f"no {kind} vectors"
    assert BUILT[kind] == COMMITTED[kind]
