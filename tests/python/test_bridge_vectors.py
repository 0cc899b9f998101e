"""The firmware bridge's wire format checked by a second implementation:
every test vector of firmware-bridge/README.md is rebuilt here from the
README's field tables with `struct` and the `crc32c` package (the Rust
encoder uses the `crc` crate), and firmware-bridge/tests/vectors.rs, which
the Rust encoder must reproduce, holds the same bytes."""

import pathlib
import re
import struct

import crc32c
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = (ROOT / "firmware-bridge" / "README.md").read_text()
RUST_VECTORS = (ROOT / "firmware-bridge" / "tests" / "vectors.rs").read_text()

SET_POINT, HEARTBEAT, STOP, STATUS = 1, 2, 3, 4
LENGTHS = {SET_POINT: 60, HEARTBEAT: 32, STOP: 36, STATUS: 100}


def message(kind, session, sequence, timestamp_ns, payload=b""):
    """Header (magic, version 1, type, length, session, sequence, timestamp),
    payload, then the CRC-32C of everything before it, little-endian."""
    body = b"TCTB" + struct.pack("<BBHIQQ", 1, kind, LENGTHS[kind], session, sequence, timestamp_ns) + payload
    assert len(body) + 4 == LENGTHS[kind]
    return body + struct.pack("<I", crc32c.crc32c(body))


# The five vectors, from the values the README states for each.
EXPECTED = [
    message(SET_POINT, 1, 1, 1_000_000_000, struct.pack("<B3x3d", 0, 0.01, -0.02, 0.0)),
    message(SET_POINT, 1, 2, 1_010_000_000, struct.pack("<B3x3d", 1, 0.0001, 0.0, -0.00025)),
    message(HEARTBEAT, 1, 3, 1_020_000_000),
    message(STOP, 1, 4, 1_030_000_000, struct.pack("<B3x", 0)),
    message(
        STATUS,
        0xCAFEF00D,
        7,
        5_000_000_000,
        struct.pack("<QB3xII3d3d", 2, 1, 50_000, 0, 0.1, 0.2, 0.3, 0.01, -0.02, 0.0),
    ),
]


def hex_blocks(text):
    return re.findall(r"\b(54435442[0-9a-f]+)\b", text)


def test_the_crc_is_crc32c():
    assert crc32c.crc32c(b"123456789") == 0xE3069283  # the README's check value


def test_the_readme_vectors_are_what_an_independent_encoder_makes():
    section = README[README.index("## Test vectors") :]
    assert hex_blocks(section) == [m.hex() for m in EXPECTED]


def test_the_rust_vectors_are_the_readme_vectors():
    assert hex_blocks(RUST_VECTORS) == [m.hex() for m in EXPECTED]


@pytest.mark.parametrize("index", range(len(EXPECTED)))
def test_a_flipped_bit_breaks_the_crc(index):
    data = bytearray(EXPECTED[index])
    data[10] ^= 0x04
    assert struct.unpack("<I", data[-4:])[0] != crc32c.crc32c(bytes(data[:-4]))
