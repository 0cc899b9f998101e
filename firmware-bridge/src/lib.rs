//! A versioned binary protocol for streaming translational set-points
//! (velocity or delta-pose, base frame) from libtactile to robot
//! controller firmware and vendor-controller adapters over UDP.
//!
//! The core is `#![no_std]` and never allocates, so a microcontroller
//! runs the same code as the host:
//!
//! - [`wire`]: fixed-size little-endian messages with a CRC-32C; encode
//!   into `&mut [u8]`, decode a datagram into a typed [`wire::Message`]
//!   or a typed [`wire::DecodeError`], never a panic.
//! - [`accept`]: the session, sequence and age rules a receiver applies
//!   before acting on a message.
//!
//! With the `std` feature (the host side):
//!
//! - `link`: a UDP socket made with `socket2` (non-blocking, DSCP EF,
//!   small receive buffer) with a peer allow-list.
//! - `host`: the host's end: sends set-points, heartbeats and stops,
//!   follows the receiver's status and reports the link's state.
//! - `receiver`: a reference receiver that plays the firmware (a
//!   simulated 3-axis set with its own limits and watchdog), in-process
//!   on a thread or as the `bridge-receiver` binary.
//! - `relay`: a lossy UDP relay (loss, duplication, reordering,
//!   corruption, stalls, from a seeded RNG) for tests and the HIL rig.
//!
//! ```
//! use tactile_firmware_bridge::wire::*;
//! let m = Message::new(
//!     Header { session: 1, sequence: 1, timestamp_ns: 0 },
//!     Body::SetPoint(SetPoint { kind: SetPointKind::Velocity, value: [0.01, 0.0, 0.0] }),
//! );
//! let mut buf = [0u8; MAX_MESSAGE_LEN];
//! let n = m.encode(&mut buf).unwrap();
//! assert_eq!(Message::decode(&buf[..n]), Ok(m));
//! ```
//!
//! `README.md` beside this crate is the wire format's reference.
#![no_std]

#[cfg(feature = "std")]
extern crate std;

pub mod accept;
pub mod wire;

#[cfg(feature = "std")]
pub mod clock;
#[cfg(feature = "std")]
pub mod host;
#[cfg(feature = "std")]
pub mod link;
#[cfg(feature = "std")]
pub mod receiver;
#[cfg(feature = "std")]
pub mod relay;
