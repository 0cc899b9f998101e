//! The test vectors of README.md: encode gives exactly these bytes and
//! decode gives back the values. tests/python/test_bridge_vectors.py
//! rebuilds the same bytes with a second implementation (`struct`,
//! `hmac` and `hashlib`) and checks that this file and the README agree.

use tactile_firmware_bridge::wire::*;

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// The README's key: bytes 0x00 to 0x1f.
fn psk() -> Psk {
    Psk::new(std::array::from_fn(|i| i as u8))
}

const HOST_NONCE: [u8; NONCE_LEN] = [0xa0; NONCE_LEN];
const RECEIVER_NONCE: [u8; NONCE_LEN] = [0xb1; NONCE_LEN];
const SESSION: u32 = 0x2A2B_2C2D;

/// Which key each vector is sealed with.
#[derive(Clone, Copy, Debug)]
enum Key {
    Handshake,
    HostToReceiver,
    ReceiverToHost,
}

fn key(k: Key) -> MacKey {
    let keys = psk().session_keys(&HOST_NONCE, &RECEIVER_NONCE, SESSION);
    match k {
        Key::Handshake => psk().handshake_key(),
        Key::HostToReceiver => keys.host_to_receiver,
        Key::ReceiverToHost => keys.receiver_to_host,
    }
}

fn vectors() -> Vec<(Message, Key, &'static str)> {
    let h = |session, sequence, timestamp_ns| Header {
        session,
        sequence,
        timestamp_ns,
    };
    vec![
        (
            Message::new(
                h(NO_SESSION, 1, 1_000_000_000),
                Body::Hello(Hello {
                    host_nonce: HOST_NONCE,
                }),
            ),
            Key::Handshake,
            "5443544202053c0000000000010000000000000000ca9a3b00000000a0a0a0a0a0a0a0a0a0a0a0a0a0a0a0a0edb85a5cee77dcaf285ae41a010d6877",
        ),
        (
            Message::new(
                h(SESSION, 0, 7_000_000_000),
                Body::Challenge(Challenge {
                    host_nonce: HOST_NONCE,
                    receiver_nonce: RECEIVER_NONCE,
                    watchdog_us: 50_000,
                    lifetime_us: 50_000,
                }),
            ),
            Key::Handshake,
            "54435442020654002d2c2b2a000000000000000000863ba101000000a0a0a0a0a0a0a0a0a0a0a0a0a0a0a0a0b1b1b1b1b1b1b1b1b1b1b1b1b1b1b1b150c3000050c30000309ab4fcecee5f508c65f51cc2ea49d3",
        ),
        (
            Message::new(
                h(SESSION, 1, 1_001_000_000),
                Body::SetPoint(SetPoint {
                    kind: SetPointKind::Velocity,
                    value: [0.01, -0.02, 0.0],
                }),
            ),
            Key::HostToReceiver,
            "54435442020148002d2c2b2a0100000000000000400caa3b00000000000000007b14ae47e17a843f7b14ae47e17a94bf00000000000000001c9d45dcb3ed5d601348d80f2f7cfeb1",
        ),
        (
            Message::new(
                h(SESSION, 2, 1_010_000_000),
                Body::SetPoint(SetPoint {
                    kind: SetPointKind::DeltaPose,
                    value: [0.0001, 0.0, -0.00025],
                }),
            ),
            Key::HostToReceiver,
            "54435442020148002d2c2b2a02000000000000008060333c00000000010000002d431cebe2361a3f0000000000000000fca9f1d24d6230bfa306e640b2b43940c3dd09d9c78c81a8",
        ),
        (
            Message::new(h(SESSION, 3, 1_020_000_000), Body::Heartbeat),
            Key::HostToReceiver,
            "5443544202022c002d2c2b2a030000000000000000f7cb3c000000007c8d37134bab1fa19c3af192822878ea",
        ),
        (
            Message::new(
                h(SESSION, 4, 1_030_000_000),
                Body::Stop(StopReason::Requested),
            ),
            Key::HostToReceiver,
            "54435442020330002d2c2b2a0400000000000000808d643d0000000000000000c5d2d9a529150df2746f76f4cba6aa6e",
        ),
        (
            Message::new(
                h(NO_SESSION, 5, 1_040_000_000),
                Body::Stop(StopReason::Fault),
            ),
            Key::Handshake,
            "54435442020330000000000005000000000000000024fd3d00000000010000007558d36a0eeb261ded8202352dfc13bc",
        ),
        (
            Message::new(
                h(SESSION, 7, 7_005_000_000),
                Body::Status(Status {
                    applied_sequence: 2,
                    state: ReceiverState::Running,
                    watchdog_us: 50_000,
                    rejected: 0,
                    position: [0.1, 0.2, 0.3],
                    velocity: [0.01, -0.02, 0.0],
                }),
            ),
            Key::ReceiverToHost,
            "54435442020470002d2c2b2a070000000000000040d187a10100000002000000000000000100000050c30000000000009a9999999999b93f9a9999999999c93f333333333333d33f7b14ae47e17a843f7b14ae47e17a94bf0000000000000000772d8f66c40d6a0673bf3c28d3f23312",
        ),
    ]
}

#[test]
fn encode_gives_exactly_the_committed_bytes() {
    for (m, k, expected) in vectors() {
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&key(k), &mut buf).unwrap();
        assert_eq!(hex(&buf[..n]), expected, "{m:?} under {k:?}");
    }
}

#[test]
fn decode_gives_back_the_values() {
    for (m, k, bytes) in vectors() {
        let sealed = Message::open(&unhex(bytes)).map(|s| s.key_class());
        assert!(sealed.is_ok(), "{m:?}");
        assert_eq!(Message::decode(&unhex(bytes), &key(k)), Ok(m));
    }
}

#[test]
fn the_readme_lists_the_same_vectors() {
    let readme = include_str!("../README.md");
    for (m, _, bytes) in vectors() {
        assert!(readme.contains(bytes), "README lacks {m:?}: {bytes}");
    }
}
