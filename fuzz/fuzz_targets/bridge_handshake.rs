//! The receiver's session logic (`session::Responder`, no_std as firmware
//! builds it) driven by an honest host and an attacker at once, both
//! chosen by the input: hellos, sealed messages, raw attacker bytes,
//! replays and bit flips of the honest host's datagrams, and time.
//!
//! Never a panic; never a message acted on that the honest host did not
//! seal itself (whatever the attacker sends without the key is refused, or
//! at most opens a challenge or stops the robot); never one of the host's
//! datagrams acted on twice (a replay). A datagram of the host's that was
//! refused when it came (a new session while the robot moved) may still be
//! acted on when a replay of it comes first later: the network could have
//! delayed it as well.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tactile_firmware_bridge::session::{Accepted, CHALLENGE_RANDOM_LEN, Responder};
use tactile_firmware_bridge::wire::*;

const PSK: Psk = Psk::new([0x24; KEY_LEN]);

struct Host {
    nonce: [u8; NONCE_LEN],
    session: Option<(u32, SessionKeys)>,
    sequence: u64,
    /// Every datagram it sealed.
    sent: Vec<Vec<u8>>,
}

impl Host {
    fn seal(&mut self, m: &Message, key: &MacKey) -> Vec<u8> {
        let mut out = [0u8; MAX_MESSAGE_LEN];
        let n = m
            .encode(key, &mut out)
            .expect("the host seals what it builds");
        let bytes = out[..n].to_vec();
        self.sent.push(bytes.clone());
        bytes
    }
}

struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }
    fn bytes(&mut self, n: usize) -> Option<&[u8]> {
        if self.0.len() < n {
            return None;
        }
        let (b, rest) = self.0.split_at(n);
        self.0 = rest;
        Some(b)
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input(data);
    let mut rx = Responder::new(PSK, 25_000_000, 1_000_000_000);
    let mut host = Host {
        nonce: [0; NONCE_LEN],
        session: None,
        sequence: 0,
        sent: Vec::new(),
    };
    let mut now: u64 = 1_000_000_000;
    let mut moving = false;
    let mut counter = 0u32;
    let mut acted_on: Vec<Vec<u8>> = Vec::new();
    while let Some(op) = input.byte() {
        // What arrives at the receiver, and whether the honest host sent it
        // just now.
        let (bytes, honest) = match op % 6 {
            0 => {
                let Some(len) = input.byte() else { break };
                let Some(b) = input.bytes(usize::from(len) % 120) else {
                    break;
                };
                (b.to_vec(), false)
            }
            1 => {
                let Some(n) = input.bytes(NONCE_LEN) else {
                    break;
                };
                host.nonce.copy_from_slice(n);
                host.session = None;
                let m = Message::new(
                    Header {
                        session: NO_SESSION,
                        sequence: 1,
                        timestamp_ns: now,
                    },
                    Body::Hello(Hello {
                        host_nonce: host.nonce,
                    }),
                );
                (host.seal(&m, &PSK.handshake_key()), true)
            }
            2 => {
                let Some((session, keys)) = host.session.clone() else {
                    continue;
                };
                let Some(kind) = input.byte() else { break };
                host.sequence += 1;
                let body = match kind % 3 {
                    0 => Body::SetPoint(SetPoint {
                        kind: SetPointKind::Velocity,
                        value: [f64::from(kind) * 1e-3, 0.0, 0.0],
                    }),
                    1 => Body::Heartbeat,
                    _ => Body::Stop(StopReason::Requested),
                };
                let m = Message::new(
                    Header {
                        session,
                        sequence: host.sequence,
                        timestamp_ns: now,
                    },
                    body,
                );
                (host.seal(&m, &keys.host_to_receiver), true)
            }
            3 => {
                let Some(t) = input.bytes(2) else { break };
                now += u64::from(u16::from_le_bytes([t[0], t[1]])) * 10_000;
                rx.expire(now);
                continue;
            }
            4 => {
                // A replay of one of the honest host's datagrams, perhaps
                // with one bit flipped: an attacker's, not the host's act.
                let (Some(i), Some(bit)) = (input.byte(), input.byte()) else {
                    break;
                };
                if host.sent.is_empty() {
                    continue;
                }
                let mut b = host.sent[usize::from(i) % host.sent.len()].clone();
                if bit & 0x80 != 0 {
                    let at = usize::from(bit & 0x7f) % (b.len() * 8);
                    b[at / 8] ^= 1 << (at % 8);
                }
                (b, false)
            }
            _ => {
                moving = !moving;
                continue;
            }
        };
        counter += 1;
        let c = counter.to_le_bytes();
        let result = rx.receive(&bytes, now, moving, |r: &mut [u8; CHALLENGE_RANDOM_LEN]| {
            // Fresh per challenge (a counter stands in for the RNG: never
            // the same bytes twice in one input).
            r.iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = c[i % 4] ^ (i as u8).wrapping_mul(37));
        });
        match result {
            Ok(Accepted::Session { message, began, .. }) => {
                // Only what the honest host sealed gets through, once.
                assert!(
                    host.sent.contains(&bytes),
                    "acted on a datagram the host never sealed: {message:?}"
                );
                assert!(
                    !acted_on.contains(&bytes),
                    "acted on the same datagram twice: {message:?}"
                );
                acted_on.push(bytes.clone());
                assert!(matches!(
                    message.body,
                    Body::SetPoint(_) | Body::Heartbeat | Body::Stop(_)
                ));
                assert_eq!(rx.session(), Some(message.header.session));
                if began {
                    assert_eq!(rx.pending_session(), None);
                }
            }
            Ok(Accepted::Hello) => {
                if honest {
                    let mut out = [0u8; MAX_MESSAGE_LEN];
                    let n = rx.challenge(now, 50_000, 50_000, &mut out);
                    assert!(n > 0, "a hello left no challenge open");
                    let m = Message::decode(&out[..n], &PSK.handshake_key())
                        .expect("the challenge verifies");
                    let Body::Challenge(ch) = m.body else {
                        panic!("{m:?}")
                    };
                    assert_eq!(ch.host_nonce, host.nonce);
                    assert_ne!(m.header.session, NO_SESSION);
                    let keys =
                        PSK.session_keys(&ch.host_nonce, &ch.receiver_nonce, m.header.session);
                    host.session = Some((m.header.session, keys));
                    host.sequence = 0;
                }
            }
            Ok(Accepted::StopFromOutside) => {}
            Err(_) => {}
        }
    }
});
