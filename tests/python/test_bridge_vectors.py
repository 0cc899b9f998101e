"""The firmware bridge's wire format checked by a second implementation:
every test vector of firmware-bridge/README.md is rebuilt here from the
README's field tables and key derivation with `struct`, `hmac` and
`hashlib` (the Rust encoder uses the RustCrypto `hmac` and `sha2` crates),
and firmware-bridge/tests/vectors.rs, which the Rust encoder must
reproduce, holds the same bytes."""

import hashlib
import hmac
import pathlib
import re
import struct

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = (ROOT / "firmware-bridge" / "README.md").read_text()
RUST_VECTORS = (ROOT / "firmware-bridge" / "tests" / "vectors.rs").read_text()

SET_POINT, HEARTBEAT, STOP, STATUS, HELLO, CHALLENGE = 1, 2, 3, 4, 5, 6
PAYLOAD = {SET_POINT: 28, HEARTBEAT: 0, STOP: 4, STATUS: 68, HELLO: 16, CHALLENGE: 40}
HEADER, TAG = 28, 16

# The README's test-vector inputs.
PSK = bytes(range(32))
HOST_NONCE = b"\xa0" * 16
RECEIVER_NONCE = b"\xb1" * 16
SESSION = 0x2A2B2C2D


def mac(key, data):
    return hmac.new(key, data, hashlib.sha256).digest()


def session_key(label):
    return mac(PSK, label + HOST_NONCE + RECEIVER_NONCE + struct.pack("<I", SESSION))


HANDSHAKE_KEY = mac(PSK, b"TCTB v2 handshake")
HOST_TO_RECEIVER = session_key(b"TCTB v2 host to receiver")
RECEIVER_TO_HOST = session_key(b"TCTB v2 receiver to host")


def message(kind, key, session, sequence, timestamp_ns, payload=b""):
    """Header (magic, version 2, type, length, session, sequence, timestamp),
    payload, then the first 16 bytes of HMAC-SHA-256 of everything before it."""
    length = HEADER + PAYLOAD[kind] + TAG
    body = b"TCTB" + struct.pack("<BBHIQQ", 2, kind, length, session, sequence, timestamp_ns) + payload
    assert len(body) + TAG == length
    return body + mac(key, body)[:TAG]


EXPECTED = [
    message(HELLO, HANDSHAKE_KEY, 0, 1, 1_000_000_000, HOST_NONCE),
    message(
        CHALLENGE,
        HANDSHAKE_KEY,
        SESSION,
        0,
        7_000_000_000,
        HOST_NONCE + RECEIVER_NONCE + struct.pack("<II", 50_000, 50_000),
    ),
    message(SET_POINT, HOST_TO_RECEIVER, SESSION, 1, 1_001_000_000, struct.pack("<B3x3d", 0, 0.01, -0.02, 0.0)),
    message(SET_POINT, HOST_TO_RECEIVER, SESSION, 2, 1_010_000_000, struct.pack("<B3x3d", 1, 0.0001, 0.0, -0.00025)),
    message(HEARTBEAT, HOST_TO_RECEIVER, SESSION, 3, 1_020_000_000),
    message(STOP, HOST_TO_RECEIVER, SESSION, 4, 1_030_000_000, struct.pack("<B3x", 0)),
    message(STOP, HANDSHAKE_KEY, 0, 5, 1_040_000_000, struct.pack("<B3x", 1)),
    message(
        STATUS,
        RECEIVER_TO_HOST,
        SESSION,
        7,
        7_005_000_000,
        struct.pack("<QB3xII3d3d", 2, 1, 50_000, 0, 0.1, 0.2, 0.3, 0.01, -0.02, 0.0),
    ),
]


def hex_blocks(text):
    return re.findall(r"\b(54435442[0-9a-f]+)\b", text)


def test_hmac_sha256_is_the_rfc_4231_function():
    # RFC 4231, test case 2.
    assert mac(b"Jefe", b"what do ya want for nothing?").hex() == (
        "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
    )


def test_the_readme_states_the_derived_keys():
    for key in (HANDSHAKE_KEY, HOST_TO_RECEIVER, RECEIVER_TO_HOST):
        assert key.hex() in README


def test_the_readme_vectors_are_what_an_independent_encoder_makes():
    section = README[README.index("## Test vectors") :]
    assert hex_blocks(section) == [m.hex() for m in EXPECTED]


def test_the_rust_vectors_are_the_readme_vectors():
    assert hex_blocks(RUST_VECTORS) == [m.hex() for m in EXPECTED]


@pytest.mark.parametrize("index", range(len(EXPECTED)))
def test_a_flipped_bit_breaks_the_tag(index):
    data = bytearray(EXPECTED[index])
    data[10] ^= 0x04
    key = [HANDSHAKE_KEY, HANDSHAKE_KEY] + [HOST_TO_RECEIVER] * 4 + [HANDSHAKE_KEY, RECEIVER_TO_HOST]
    assert mac(key[index], bytes(data[:-TAG]))[:TAG] != bytes(data[-TAG:])
    assert mac(key[index], bytes(EXPECTED[index][:-TAG]))[:TAG] == EXPECTED[index][-TAG:]
