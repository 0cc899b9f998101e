//! A versioned, authenticated binary protocol for streaming translational
//! set-points (velocity or delta-pose, base frame) from libtactile to robot
//! controller firmware and vendor-controller adapters over UDP.
//!
//! The core is `#![no_std]` and never allocates, so a microcontroller
//! runs the same code as the host:
//!
//! - [`wire`]: fixed-size little-endian messages sealed with a truncated
//!   HMAC-SHA-256 under a pre-shared key ([`wire::Psk`]) or a session's
//!   keys; encode into `&mut [u8]`, open and verify a datagram into a
//!   typed [`wire::Message`] or a typed [`wire::DecodeError`], never a panic.
//! - [`accept`]: the sequence and age rules a receiver applies to
//!   authenticated messages before acting on them.
//! - [`session`]: the receiver's side of the handshake and of sessions
//!   (which key verifies which datagram, when a new session may begin).
//!
//! With the `std` feature (the host side):
//!
//! - `link`: a UDP socket made with `socket2` (non-blocking, DSCP EF,
//!   small receive buffer) with a peer allow-list.
//! - `host`: the host's end: the handshake, set-points, heartbeats and
//!   stops, the receiver's status and the link's state.
//! - `receiver`: a reference receiver that plays the firmware (a
//!   simulated 3-axis set with its own limits, watchdog and set-point
//!   lifetime), in-process on a thread or as the `bridge-receiver` binary.
//! - `keyfile`: reading, writing and generating key files.
//! - `relay`: a lossy UDP relay (loss, duplication, reordering,
//!   corruption, stalls, from a seeded RNG) for tests and the HIL rig.
//!
//! ```
//! use tactile_firmware_bridge::wire::*;
//! let psk = Psk::new([7; KEY_LEN]);
//! // The keys a handshake with these nonces sets up for session 0x2a.
//! let keys = psk.session_keys(&[1; NONCE_LEN], &[2; NONCE_LEN], 0x2a);
//! let m = Message::new(
//!     Header { session: 0x2a, sequence: 1, timestamp_ns: 0 },
//!     Body::SetPoint(SetPoint { kind: SetPointKind::Velocity, value: [0.01, 0.0, 0.0] }),
//! );
//! let mut buf = [0u8; MAX_MESSAGE_LEN];
//! let n = m.encode(&keys.host_to_receiver, &mut buf).unwrap();
//! assert_eq!(Message::decode(&buf[..n], &keys.host_to_receiver), Ok(m));
//! // Under any other key the same bytes are refused.
//! assert_eq!(Message::decode(&buf[..n], &keys.receiver_to_host), Err(DecodeError::BadTag));
//! ```
//!
//! `README.md` beside this crate is the wire format's reference.
#![no_std]

#[cfg(feature = "std")]
extern crate std;

pub mod accept;
pub mod session;
pub mod wire;

#[cfg(feature = "std")]
pub mod clock;
#[cfg(feature = "std")]
pub mod host;
#[cfg(feature = "std")]
pub mod keyfile;
#[cfg(feature = "std")]
pub mod link;
#[cfg(feature = "std")]
pub mod receiver;
#[cfg(feature = "std")]
pub mod relay;
