"""The Python codec reproduces every committed vector (the contract with the C codec)."""

from __future__ import annotations

import itertools
import json

import protocol_vectors
import pytest

COMMITTED = json.loads(protocol_vectors.PATH.read_text())
BUILT = protocol_vectors.build()


@pytest.mark.parametrize("kind", ["crc", "cobs", "frame", "stream", "torque", "telemetry"])
def test_python_codec_reproduces_the_committed_vectors(kind: str) -> None:
    assert COMMITTED[kind], f"no {kind} vectors"
    assert BUILT[kind] == COMMITTED[kind]


def test_worked_examples_in_the_spec_are_valid_frames() -> None:
    from pathlib import Path

    from wmrtrack.drivers.cobs import cobs_decode
    from wmrtrack.drivers.protocol import FrameDecoder, decode_message, encode_message

    spec = (Path(__file__).parent.parent / "docs" / "protocol.md").read_text().splitlines()
    pairs = [
        (bytes.fromhex(a.split(":")[1]), bytes.fromhex(b.split(":")[1]))
        for a, b in itertools.pairwise(spec)
        if a.strip().startswith("frame:") and b.strip().startswith("wire:")
    ]
    assert len(pairs) >= 10
    for raw, wire in pairs:
        assert cobs_decode(wire[1:-1]) == raw
        (frame,) = FrameDecoder().feed(wire)
        assert encode_message(decode_message(frame), frame.seq) == wire
