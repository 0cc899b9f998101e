//! The test vectors of README.md: encode gives exactly these bytes and
//! decode gives back the values. tests/python/test_bridge_vectors.py
//! rebuilds the same bytes with a second implementation (`struct` and the
//! `crc32c` package) and checks that this file and the README agree.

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

fn vectors() -> Vec<(Message, &'static str)> {
    let h = |session, sequence, timestamp_ns| Header {
        session,
        sequence,
        timestamp_ns,
    };
    vec![
        (
            Message::new(
                h(1, 1, 1_000_000_000),
                Body::SetPoint(SetPoint {
                    kind: SetPointKind::Velocity,
                    value: [0.01, -0.02, 0.0],
                }),
            ),
            "5443544201013c0001000000010000000000000000ca9a3b00000000000000007b14ae47e17a843f7b14ae47e17a94bf00000000000000004db1c69a",
        ),
        (
            Message::new(
                h(1, 2, 1_010_000_000),
                Body::SetPoint(SetPoint {
                    kind: SetPointKind::DeltaPose,
                    value: [0.0001, 0.0, -0.00025],
                }),
            ),
            "5443544201013c000100000002000000000000008060333c00000000010000002d431cebe2361a3f0000000000000000fca9f1d24d6230bfa4f416d1",
        ),
        (
            Message::new(h(1, 3, 1_020_000_000), Body::Heartbeat),
            "544354420102200001000000030000000000000000f7cb3c0000000080646583",
        ),
        (
            Message::new(h(1, 4, 1_030_000_000), Body::Stop(StopReason::Requested)),
            "5443544201032400010000000400000000000000808d643d00000000000000005a7602f4",
        ),
        (
            Message::new(
                h(0xCAFE_F00D, 7, 5_000_000_000),
                Body::Status(Status {
                    applied_sequence: 2,
                    state: ReceiverState::Running,
                    watchdog_us: 50_000,
                    rejected: 0,
                    position: [0.1, 0.2, 0.3],
                    velocity: [0.01, -0.02, 0.0],
                }),
            ),
            "54435442010464000df0feca070000000000000000f2052a0100000002000000000000000100000050c30000000000009a9999999999b93f9a9999999999c93f333333333333d33f7b14ae47e17a843f7b14ae47e17a94bf0000000000000000c225d163",
        ),
    ]
}

#[test]
fn encode_gives_exactly_the_committed_bytes() {
    for (m, expected) in vectors() {
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&mut buf).unwrap();
        assert_eq!(hex(&buf[..n]), expected, "{m:?}");
    }
}

#[test]
fn decode_gives_back_the_values() {
    for (m, bytes) in vectors() {
        assert_eq!(Message::decode(&unhex(bytes)), Ok(m));
    }
}

#[test]
fn the_readme_lists_the_same_vectors() {
    let readme = include_str!("../README.md");
    for (m, bytes) in vectors() {
        assert!(readme.contains(bytes), "README lacks {m:?}: {bytes}");
    }
}
