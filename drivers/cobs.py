"""Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999), written here rather than taken
from a package: the board firmware needs the same few lines in C (firmware/wmr_link.c), and
both must agree byte for byte on the shared test vectors.

COBS removes every 0x00 from a byte string at a cost of at most one byte per 254, so 0x00 can
delimit frames on the wire and a receiver resynchronises at the next 0x00 whatever came before.
"""

from __future__ import annotations


class CobsError(ValueError):
    """A byte string that is not a valid COBS encoding."""


_CODE = [bytes((i,)) for i in range(256)]


def cobs_encode(data: bytes) -> bytes:
    """Encode ``data``; the result contains no 0x00 and is 1 + len(data) // 254 bytes longer.

    Splitting at the zeros does the work in C rather than one Python step per byte; a run
    longer than 254 non-zero bytes is cut into 0xFF-coded blocks that carry no implied zero.
    """
    chunks = data.split(b"\x00")
    if len(data) < 0xFE:  # every frame of the protocol: no 0xFF blocks possible
        return b"".join([part for chunk in chunks for part in (_CODE[len(chunk) + 1], chunk)])
    out = bytearray()
    last = len(chunks) - 1
    for k, chunk in enumerate(chunks):
        full_block = False
        while len(chunk) >= 0xFE:
            out.append(0xFF)
            out += chunk[:0xFE]
            chunk = chunk[0xFE:]
            full_block = True
        # canonical form: input that ends on a full 0xFF block gets no empty trailing block
        if k == last and full_block and not chunk:
            break
        out.append(len(chunk) + 1)
        out += chunk
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS block (without its 0x00 delimiter).

    Raises
    ------
    CobsError
        On an empty input, a 0x00 inside it, or a code byte that points past the end.
    """
    n = len(data)
    if n == 0:
        raise CobsError("empty COBS block")
    if 0 in data:
        raise CobsError(f"0x00 inside a COBS block at offset {data.index(0)}")
    out = bytearray()
    i = 0
    while True:
        code = data[i]
        end = i + code
        if end > n:
            raise CobsError(f"COBS code at offset {i} runs {end - n} byte(s) past the end")
        out += data[i + 1 : end]
        if end == n:
            return bytes(out)
        # a zero is implied after every block except 0xFF blocks and the last one
        if code != 0xFF:
            out.append(0)
        i = end
