"""Build tests/data/protocol_vectors.json: the byte-exact contract between the Python codec
(drivers/protocol.py) and the C codec (firmware/wmr_link.c).

Run ``python tests/protocol_vectors.py`` to regenerate after an intended protocol change;
tests/test_protocol_vectors.py fails whenever the Python codec drifts from the file, and
tests/test_protocol_c.py whenever the C codec does.
"""

from __future__ import annotations

import json
import random
import struct
from pathlib import Path

from wmrtrack.drivers.cobs import cobs_encode
from wmrtrack.drivers.protocol import (
    MAX_PAYLOAD,
    FrameDecoder,
    TelemetryMsg,
    Torque,
    crc16,
    encode_frame,
)

PATH = Path(__file__).parent / "data" / "protocol_vectors.json"


def _f32_bits(x: float) -> str:
    return struct.pack("<f", x)[::-1].hex()  # big-endian hex of the IEEE-754 bits


def build() -> dict:
    rng = random.Random(20240605)
    raws = [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", b"\x11\x00\x00\x00", b"123456789"]
    raws += [bytes(range(1, 255)), bytes(range(0, 255)), bytes(range(1, 256)), bytes(600)]
    raws += [bytes(rng.choice([0, rng.randrange(1, 256)]) for _ in range(n)) for n in (5, 60, 300)]
    vectors: dict = {
        "crc": [{"data": r.hex(), "crc": crc16(r)} for r in raws],
        "cobs": [{"raw": r.hex(), "enc": cobs_encode(r).hex()} for r in raws],
    }
    frames = [(0x06, 0, b""), (0x05, 0x1234, struct.pack("<ff", 0.5, -1.25))]
    frames += [(0x84, 0xFFFF, bytes(29)), (0x83, 7, b"\x07\x00\x02\x03"), (0x01, 1, b"\x01")]
    frames += [(rng.randrange(256), rng.randrange(65536), rng.randbytes(n)) for n in (3, 17, 48)]
    frames.append((0x05, 2, bytes(MAX_PAYLOAD)))
    vectors["frame"] = [
        {"type": t, "seq": s, "payload": p.hex(), "wire": encode_frame(t, s, p).hex()}
        for t, s, p in frames
    ]
    good = encode_frame(0x05, 9, struct.pack("<ff", 1.0, 2.0))
    body = bytearray(good)
    body[5] ^= 0x10
    streams = [
        good + good,
        b"\x13\x37garbage" + good + b"\xff\xfe" + good,
        bytes(body) + good,  # one bit flipped in the first copy
        encode_frame(0x06, 1, b"", version=2) + good,
        b"\x01" * 300 + good,  # overflow then resynchronise
        b"\x00\x09\x01\x02\x00" + b"\x00\x02\x01\x01\x00" + good,  # bad COBS, too short
        b"\x00" + b"\x01" * 57 + b"\x00" + good,  # decodes to 56 zeros: longer than a frame
        good[: len(good) // 2] + good,
        bytes(rng.randrange(256) for _ in range(400)) + good,
    ]
    vectors["stream"] = []
    for s in streams:
        dec = FrameDecoder()
        got = dec.feed(s)
        vectors["stream"].append(
            {
                "stream": s.hex(),
                "dropped": dec.stats.dropped,
                "frames": [
                    {"type": f.msg_type, "seq": f.seq, "payload": f.payload.hex()} for f in got
                ],
            }
        )
    torques = [(0.5, -1.25), (0.0, -0.0), (3.4e38, -1e-40), (float("inf"), float("nan"))]
    vectors["torque"] = [
        {
            "right_bits": _f32_bits(r),
            "left_bits": _f32_bits(left),
            "payload": Torque(r, left).payload().hex(),
        }
        for r, left in torques
    ]
    tels = [
        (123456, 1.5, -2.0, 0.1, 0.2, 1, 0, 77, 3),
        (0xFFFFFFFF, 0, 0, 0, 0, 2, 0x0101, 65535, 9),
    ]
    vectors["telemetry"] = []
    for t in tels:
        msg = TelemetryMsg(*t)
        vectors["telemetry"].append(
            {
                "board_time_us": t[0],
                "bits": [_f32_bits(x) for x in t[1:5]],
                "state": t[5],
                "faults": t[6],
                "last_seq": t[7],
                "rx_errors": t[8],
                "payload": msg.payload().hex(),
            }
        )
    return vectors


def to_lines(v: dict) -> str:
    """The line format firmware/test_wmr_link.c reads ("-" stands for no bytes)."""

    def h(x: str) -> str:
        return x or "-"

    lines = [f"crc {h(c['data'])} {c['crc']:04x}" for c in v["crc"]]
    lines += [f"cobs {h(c['raw'])} {c['enc']}" for c in v["cobs"]]
    lines += [f"frame {f['type']} {f['seq']} {h(f['payload'])} {f['wire']}" for f in v["frame"]]
    for s in v["stream"]:
        fr = " ".join(f"{f['type']} {f['seq']} {h(f['payload'])}" for f in s["frames"])
        lines.append(f"stream {s['stream']} {s['dropped']} {len(s['frames'])} {fr}".rstrip())
    lines += [f"torque {t['right_bits']} {t['left_bits']} {t['payload']}" for t in v["torque"]]
    for t in v["telemetry"]:
        lines.append(
            f"telemetry {t['board_time_us']} {' '.join(t['bits'])} {t['state']} {t['faults']} "
            f"{t['last_seq']} {t['rx_errors']} {t['payload']}"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    PATH.write_text(json.dumps(build(), indent=1) + "\n")
    print(f"wrote {PATH}")
