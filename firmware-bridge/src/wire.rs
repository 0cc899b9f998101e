//! The wire format, version 2: fixed-size little-endian messages, each
//! sealed with a truncated HMAC-SHA-256 tag.
//!
//! Every message is a 28-byte header, a payload whose size is fixed by the
//! message type, and a 16-byte tag: the first 16 bytes of HMAC-SHA-256 over
//! everything before it, under a key that the message's type and session
//! select ([`KeyClass`]). One message per UDP datagram, and the datagram is
//! exactly the message: trailing bytes are an error.
//! `firmware-bridge/README.md` has the byte tables, the handshake, the
//! threat model and test vectors.
//!
//! Decoding is in two steps so that nothing unauthenticated is ever read as
//! a value: [`Message::open`] checks the structure (length, magic, version,
//! type) and says which key the message needs ([`Sealed::key_class`],
//! [`Sealed::session`]); [`Sealed::verify`] checks the tag in constant time
//! and only then parses the fields. Neither panics on any input, and
//! whatever is accepted re-encodes to the same bytes (reserved bytes must
//! be zero, enums known values, floats finite). [`Message::encode`] refuses
//! what decode would refuse, so anything sent can be received.
//!
//! No allocation anywhere: a [`MacKey`] is the HMAC state after the key
//! (two SHA-256 blocks), copied per message.

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

/// First four bytes of every message: `TCTB`.
pub const MAGIC: [u8; 4] = *b"TCTB";

/// The protocol version this code speaks.
pub const VERSION: u8 = 2;

/// Bytes of the common header.
pub const HEADER_LEN: usize = 28;

/// Bytes of the tag (HMAC-SHA-256 truncated to its first 16 bytes).
pub const TAG_LEN: usize = 16;

/// Bytes of a handshake nonce.
pub const NONCE_LEN: usize = 16;

/// Bytes of a pre-shared key.
pub const KEY_LEN: usize = 32;

/// The largest message, bytes (a status).
pub const MAX_MESSAGE_LEN: usize = MessageType::Status.wire_len();

/// The session field of messages that belong to no session (hello, and a
/// stop sealed with the handshake key).
pub const NO_SESSION: u32 = 0;

type HmacSha256 = Hmac<Sha256>;

/// A robot's pre-shared key: 32 bytes that the host and the receiver
/// both hold. It is never used as a MAC key itself: [`Psk::handshake_key`]
/// and [`Psk::session_keys`] derive the keys from it.
#[derive(Clone, PartialEq, Eq)]
pub struct Psk([u8; KEY_LEN]);

impl core::fmt::Debug for Psk {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        // A key never reaches a log.
        f.write_str("Psk(..)")
    }
}

/// A keyed HMAC-SHA-256, ready to tag or verify one message.
#[derive(Clone)]
pub struct MacKey(HmacSha256);

impl core::fmt::Debug for MacKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("MacKey(..)")
    }
}

/// The two keys of one session, one per direction (so a message can never
/// be reflected back to its sender as if the other end had sent it).
#[derive(Clone, Debug)]
pub struct SessionKeys {
    /// Seals set-points, heartbeats and stops.
    pub host_to_receiver: MacKey,
    /// Seals statuses.
    pub receiver_to_host: MacKey,
}

const LABEL_HANDSHAKE: &[u8] = b"TCTB v2 handshake";
const LABEL_HOST_TO_RECEIVER: &[u8] = b"TCTB v2 host to receiver";
const LABEL_RECEIVER_TO_HOST: &[u8] = b"TCTB v2 receiver to host";

/// HMAC-SHA-256 keyed with 32 bytes. HMAC zero-pads a key shorter than
/// the hash's 64-byte block to the block (RFC 2104, section 2), so keying it
/// with the padded block is keying it with `key`, and cannot fail.
fn keyed(key: &[u8; 32]) -> HmacSha256 {
    let mut block = [0u8; 64];
    block[..32].copy_from_slice(key);
    <HmacSha256 as KeyInit>::new(&block.into())
}

fn hmac(key: &[u8; 32], parts: &[&[u8]]) -> [u8; 32] {
    let mut m = keyed(key);
    for p in parts {
        m.update(p);
    }
    m.finalize().into_bytes().into()
}

impl MacKey {
    /// The MAC keyed with `key` (32 derived bytes).
    fn from_bytes(key: &[u8; 32]) -> Self {
        MacKey(keyed(key))
    }

    /// The tag of `bytes`.
    pub fn tag(&self, bytes: &[u8]) -> [u8; TAG_LEN] {
        let mut m = self.0.clone();
        m.update(bytes);
        let full = m.finalize().into_bytes();
        let mut tag = [0u8; TAG_LEN];
        tag.copy_from_slice(&full[..TAG_LEN]);
        tag
    }

    /// Whether `tag` is the tag of `bytes` (constant time).
    pub fn verify(&self, bytes: &[u8], tag: &[u8]) -> bool {
        let mut m = self.0.clone();
        m.update(bytes);
        m.verify_truncated_left(tag).is_ok()
    }
}

impl Psk {
    /// The key with these bytes.
    pub const fn new(bytes: [u8; KEY_LEN]) -> Self {
        Psk(bytes)
    }

    /// Its bytes (to store it).
    pub const fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// The key of messages outside a session: hello, challenge, and a stop
    /// any holder of the key may send. `HMAC(psk, "TCTB v2 handshake")`.
    pub fn handshake_key(&self) -> MacKey {
        MacKey::from_bytes(&hmac(&self.0, &[LABEL_HANDSHAKE]))
    }

    /// The keys of the session that a handshake with these nonces set up:
    /// `HMAC(psk, label ‖ host nonce ‖ receiver nonce ‖ session, LE u32)`
    /// with one label per direction. Both nonces are fresh per handshake,
    /// so no key (and no captured datagram) carries over to a later session.
    pub fn session_keys(
        &self,
        host_nonce: &[u8; NONCE_LEN],
        receiver_nonce: &[u8; NONCE_LEN],
        session: u32,
    ) -> SessionKeys {
        let s = session.to_le_bytes();
        let derive = |label: &[u8]| {
            MacKey::from_bytes(&hmac(&self.0, &[label, host_nonce, receiver_nonce, &s]))
        };
        SessionKeys {
            host_to_receiver: derive(LABEL_HOST_TO_RECEIVER),
            receiver_to_host: derive(LABEL_RECEIVER_TO_HOST),
        }
    }

    /// Reads 64 hex digits (surrounding whitespace allowed).
    ///
    /// Errors: another length, or a character that is not a hex digit.
    pub fn from_hex(text: &str) -> Result<Psk, KeyError> {
        let t = text.trim().as_bytes();
        if t.len() != 2 * KEY_LEN {
            return Err(KeyError::Length { digits: t.len() });
        }
        let mut key = [0u8; KEY_LEN];
        for (i, pair) in t.chunks_exact(2).enumerate() {
            let digit = |c: u8, at: usize| match c {
                b'0'..=b'9' => Ok(c - b'0'),
                b'a'..=b'f' => Ok(c - b'a' + 10),
                b'A'..=b'F' => Ok(c - b'A' + 10),
                _ => Err(KeyError::NotHex { at }),
            };
            key[i] = digit(pair[0], 2 * i)? << 4 | digit(pair[1], 2 * i + 1)?;
        }
        Ok(Psk(key))
    }

    /// Writes it as 64 lowercase hex digits into `out`.
    pub fn write_hex(&self, out: &mut [u8; 2 * KEY_LEN]) {
        const DIGITS: &[u8; 16] = b"0123456789abcdef";
        for (i, b) in self.0.iter().enumerate() {
            out[2 * i] = DIGITS[usize::from(b >> 4)];
            out[2 * i + 1] = DIGITS[usize::from(b & 0xf)];
        }
    }
}

/// Why text is not a key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum KeyError {
    /// Not 64 hex digits.
    #[error("a key is 64 hex digits (32 bytes), this has {digits} characters")]
    Length {
        /// Characters found.
        digits: usize,
    },
    /// A character that is not a hex digit.
    #[error("character {at} of the key is not a hex digit")]
    NotHex {
        /// Its position.
        at: usize,
    },
}

/// The kind of a message (byte 5 of the header).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MessageType {
    /// Host → receiver: a velocity or delta-pose set-point.
    SetPoint = 1,
    /// Host → receiver: "still here", no new set-point.
    Heartbeat = 2,
    /// Host → receiver: stop now.
    Stop = 3,
    /// Receiver → host: what was applied, the receiver's state and position.
    Status = 4,
    /// Host → receiver: the host's nonce, asking for a session.
    Hello = 5,
    /// Receiver → host: both nonces and the new session's number.
    Challenge = 6,
}

impl MessageType {
    /// The type with wire value `byte`.
    pub const fn from_byte(byte: u8) -> Option<MessageType> {
        match byte {
            1 => Some(MessageType::SetPoint),
            2 => Some(MessageType::Heartbeat),
            3 => Some(MessageType::Stop),
            4 => Some(MessageType::Status),
            5 => Some(MessageType::Hello),
            6 => Some(MessageType::Challenge),
            _ => None,
        }
    }

    /// Payload bytes of this type.
    pub const fn payload_len(self) -> usize {
        match self {
            MessageType::SetPoint => 28,
            MessageType::Heartbeat => 0,
            MessageType::Stop => 4,
            MessageType::Status => 68,
            MessageType::Hello => NONCE_LEN,
            MessageType::Challenge => 2 * NONCE_LEN + 8,
        }
    }

    /// Whole-message bytes of this type (header, payload, tag).
    pub const fn wire_len(self) -> usize {
        HEADER_LEN + self.payload_len() + TAG_LEN
    }
}

/// Which key seals a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KeyClass {
    /// [`Psk::handshake_key`]: hello, challenge, and a stop of session
    /// [`NO_SESSION`].
    Handshake,
    /// The session's [`SessionKeys::host_to_receiver`]: set-points,
    /// heartbeats, stops.
    HostToReceiver,
    /// The session's [`SessionKeys::receiver_to_host`]: statuses.
    ReceiverToHost,
}

/// The header fields a sender chooses (magic, version, type and length
/// follow from the message).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Header {
    /// The session, which the receiver chose in its challenge
    /// ([`NO_SESSION`] for a hello and a handshake-keyed stop).
    pub session: u32,
    /// Strictly increasing per sender and session, from 1.
    pub sequence: u64,
    /// Sender's monotonic clock at sending, ns.
    pub timestamp_ns: u64,
}

/// What a set-point's three numbers mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SetPointKind {
    /// A Cartesian velocity, m/s, held until the next set-point or until
    /// the receiver's set-point lifetime runs out, whichever is first.
    Velocity = 0,
    /// A Cartesian displacement of the position set-point, m, applied once.
    DeltaPose = 1,
}

/// A translational set-point in the robot's base frame.
///
/// Translation only: libtactile's frames contract is translational
/// compliance (the policy outputs a linear velocity, the tool's
/// orientation is held), so there is nothing rotational to send; a later
/// protocol version would add it as a new message type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetPoint {
    /// Velocity or delta-pose.
    pub kind: SetPointKind,
    /// x, y, z in the base frame: m/s for velocity, m for delta-pose.
    pub value: [f64; 3],
}

/// Why the host asks for a stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum StopReason {
    /// The application asked for it (end of a run, operator).
    Requested = 0,
    /// The host's controller failed (it stops the robot before reporting).
    Fault = 1,
    /// The host is shutting down.
    Shutdown = 2,
}

/// The receiver's motion state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ReceiverState {
    /// No set-point applied yet since start-up.
    Idle = 0,
    /// Following set-points.
    Running = 1,
    /// Stopped: no valid message within the watchdog period.
    StoppedByWatchdog = 2,
    /// Stopped by an explicit stop message.
    StoppedByCommand = 3,
    /// Stopped: the last velocity set-point outlived its lifetime (the
    /// session is alive; heartbeats alone do not keep a robot moving).
    SetPointExpired = 4,
}

/// Receiver → host, after every accepted message and when its state changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Sequence of the last set-point applied (0: none yet in this session).
    pub applied_sequence: u64,
    /// Motion state.
    pub state: ReceiverState,
    /// The receiver's watchdog period, µs.
    pub watchdog_us: u32,
    /// Messages the receiver has refused since start-up (any reason).
    pub rejected: u32,
    /// Measured tool position, base frame, m.
    pub position: [f64; 3],
    /// Measured tool velocity, base frame, m/s.
    pub velocity: [f64; 3],
}

/// Host → receiver: the start of a handshake.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Hello {
    /// Fresh random bytes, one per connection attempt.
    pub host_nonce: [u8; NONCE_LEN],
}

/// Receiver → host: the answer to a hello. The header's session is the
/// new session; its keys are [`Psk::session_keys`] of the two nonces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Challenge {
    /// The hello's nonce, echoed (the host knows the answer is fresh).
    pub host_nonce: [u8; NONCE_LEN],
    /// Fresh random bytes of the receiver (no earlier session's datagram
    /// is valid in this one).
    pub receiver_nonce: [u8; NONCE_LEN],
    /// The receiver's watchdog period, µs.
    pub watchdog_us: u32,
    /// The receiver's velocity set-point lifetime, µs.
    pub lifetime_us: u32,
}

/// The payload of a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Body {
    /// A set-point.
    SetPoint(SetPoint),
    /// A heartbeat (no payload).
    Heartbeat,
    /// A stop.
    Stop(StopReason),
    /// A status.
    Status(Status),
    /// A hello.
    Hello(Hello),
    /// A challenge.
    Challenge(Challenge),
}

impl Body {
    /// Its message type.
    pub const fn message_type(&self) -> MessageType {
        match self {
            Body::SetPoint(_) => MessageType::SetPoint,
            Body::Heartbeat => MessageType::Heartbeat,
            Body::Stop(_) => MessageType::Stop,
            Body::Status(_) => MessageType::Status,
            Body::Hello(_) => MessageType::Hello,
            Body::Challenge(_) => MessageType::Challenge,
        }
    }
}

/// Which key a message of type `ty` in `session` needs, or `None` if that
/// type cannot have that session (a hello in a session, a set-point
/// outside one, a challenge without one).
pub const fn key_class(ty: MessageType, session: u32) -> Option<KeyClass> {
    match (ty, session) {
        (MessageType::Hello, NO_SESSION) => Some(KeyClass::Handshake),
        (MessageType::Stop, NO_SESSION) => Some(KeyClass::Handshake),
        (MessageType::Challenge, s) if s != NO_SESSION => Some(KeyClass::Handshake),
        (MessageType::Hello | MessageType::Challenge, _) => None,
        (_, NO_SESSION) => None,
        (MessageType::Status, _) => Some(KeyClass::ReceiverToHost),
        _ => Some(KeyClass::HostToReceiver),
    }
}

/// One message: header and body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Message {
    /// Session, sequence, timestamp.
    pub header: Header,
    /// What it says.
    pub body: Body,
}

/// Why bytes are not a message. Ordered as decode checks them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// Shorter than a header and a tag.
    #[error("{len} bytes is shorter than the smallest message ({min})")]
    TooShort {
        /// Bytes given.
        len: usize,
        /// The smallest message.
        min: usize,
    },
    /// The first four bytes are not `TCTB`.
    #[error("bad magic {found:02x?}")]
    BadMagic {
        /// What was there.
        found: [u8; 4],
    },
    /// A protocol version this code does not speak.
    #[error("protocol version {found}, this end speaks {VERSION}")]
    UnsupportedVersion {
        /// The message's version.
        found: u8,
    },
    /// An unknown message type.
    #[error("unknown message type {found}")]
    UnknownType {
        /// The type byte.
        found: u8,
    },
    /// The length field or the datagram's size is not the type's length.
    #[error("{ty:?} must be {expected} bytes; length field {field}, datagram {got}")]
    BadLength {
        /// The message type.
        ty: MessageType,
        /// Its fixed length.
        expected: usize,
        /// The header's length field.
        field: usize,
        /// The datagram's size.
        got: usize,
    },
    /// A type that cannot have this session (see [`key_class`]).
    #[error("{ty:?} cannot have session {session:#x}")]
    BadSession {
        /// The message type.
        ty: MessageType,
        /// The header's session.
        session: u32,
    },
    /// The tag is not the contents' tag under the key given: forged,
    /// corrupted, or sealed with another key (another session, another
    /// robot's key).
    #[error("the tag does not authenticate the message")]
    BadTag,
    /// A field holds a value outside its domain (a reserved byte not zero,
    /// an unknown enum value).
    #[error("bad {field}: {value}")]
    BadField {
        /// The field.
        field: &'static str,
        /// Its value.
        value: u64,
    },
    /// A number is NaN or infinite.
    #[error("non-finite {field}")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
}

/// Why a message cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// The output buffer is too small.
    #[error("{needed}-byte message does not fit in {available} bytes")]
    BufferTooSmall {
        /// The message's length.
        needed: usize,
        /// The buffer's.
        available: usize,
    },
    /// A number is NaN or infinite (the receiver would refuse it).
    #[error("non-finite {field}")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A type that cannot have this session (see [`key_class`]).
    #[error("{ty:?} cannot have session {session:#x}")]
    BadSession {
        /// The message type.
        ty: MessageType,
        /// The header's session.
        session: u32,
    },
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn put_f64s(out: &mut [u8], v: &[f64; 3]) {
    for (chunk, x) in out.chunks_exact_mut(8).zip(v) {
        chunk.copy_from_slice(&x.to_le_bytes());
    }
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn nonce_at(b: &[u8], at: usize) -> [u8; NONCE_LEN] {
    let mut a = [0u8; NONCE_LEN];
    a.copy_from_slice(&b[at..at + NONCE_LEN]);
    a
}

fn f64s_at(b: &[u8], at: usize, field: &'static str) -> Result<[f64; 3], DecodeError> {
    let v = [
        f64::from_bits(u64_at(b, at)),
        f64::from_bits(u64_at(b, at + 8)),
        f64::from_bits(u64_at(b, at + 16)),
    ];
    if finite3(&v) {
        Ok(v)
    } else {
        Err(DecodeError::NonFinite { field })
    }
}

fn zero(b: &[u8], field: &'static str) -> Result<(), DecodeError> {
    match b.iter().position(|&x| x != 0) {
        None => Ok(()),
        Some(i) => Err(DecodeError::BadField {
            field,
            value: u64::from(b[i]),
        }),
    }
}

/// A datagram whose structure is a message's, its tag not yet checked.
/// Nothing in it is trustworthy but its size: [`Sealed::session`] and
/// [`Sealed::key_class`] only choose the key to verify with.
#[derive(Debug, Clone, Copy)]
pub struct Sealed<'a> {
    bytes: &'a [u8],
    ty: MessageType,
    key_class: KeyClass,
}

impl<'a> Sealed<'a> {
    /// Its type.
    pub fn message_type(&self) -> MessageType {
        self.ty
    }

    /// The session it claims (unauthenticated).
    pub fn session(&self) -> u32 {
        u32_at(self.bytes, 8)
    }

    /// The key it needs.
    pub fn key_class(&self) -> KeyClass {
        self.key_class
    }

    /// Checks the tag under `key` (constant time), then the fields.
    ///
    /// Errors: [`DecodeError::BadTag`]; then a reserved byte not zero, an
    /// unknown enum value or a non-finite number.
    pub fn verify(&self, key: &MacKey) -> Result<Message, DecodeError> {
        let bytes = self.bytes;
        let len = bytes.len();
        if !key.verify(&bytes[..len - TAG_LEN], &bytes[len - TAG_LEN..]) {
            return Err(DecodeError::BadTag);
        }
        let header = Header {
            session: u32_at(bytes, 8),
            sequence: u64_at(bytes, 12),
            timestamp_ns: u64_at(bytes, 20),
        };
        let p = &bytes[HEADER_LEN..len - TAG_LEN];
        let body = match self.ty {
            MessageType::SetPoint => {
                let kind = match p[0] {
                    0 => SetPointKind::Velocity,
                    1 => SetPointKind::DeltaPose,
                    k => {
                        return Err(DecodeError::BadField {
                            field: "set-point kind",
                            value: u64::from(k),
                        });
                    }
                };
                zero(&p[1..4], "set-point reserved")?;
                Body::SetPoint(SetPoint {
                    kind,
                    value: f64s_at(p, 4, "set-point value")?,
                })
            }
            MessageType::Heartbeat => Body::Heartbeat,
            MessageType::Stop => {
                let reason = match p[0] {
                    0 => StopReason::Requested,
                    1 => StopReason::Fault,
                    2 => StopReason::Shutdown,
                    r => {
                        return Err(DecodeError::BadField {
                            field: "stop reason",
                            value: u64::from(r),
                        });
                    }
                };
                zero(&p[1..4], "stop reserved")?;
                Body::Stop(reason)
            }
            MessageType::Status => {
                let state = match p[8] {
                    0 => ReceiverState::Idle,
                    1 => ReceiverState::Running,
                    2 => ReceiverState::StoppedByWatchdog,
                    3 => ReceiverState::StoppedByCommand,
                    4 => ReceiverState::SetPointExpired,
                    s => {
                        return Err(DecodeError::BadField {
                            field: "receiver state",
                            value: u64::from(s),
                        });
                    }
                };
                zero(&p[9..12], "status reserved")?;
                Body::Status(Status {
                    applied_sequence: u64_at(p, 0),
                    state,
                    watchdog_us: u32_at(p, 12),
                    rejected: u32_at(p, 16),
                    position: f64s_at(p, 20, "status position")?,
                    velocity: f64s_at(p, 44, "status velocity")?,
                })
            }
            MessageType::Hello => Body::Hello(Hello {
                host_nonce: nonce_at(p, 0),
            }),
            MessageType::Challenge => Body::Challenge(Challenge {
                host_nonce: nonce_at(p, 0),
                receiver_nonce: nonce_at(p, NONCE_LEN),
                watchdog_us: u32_at(p, 2 * NONCE_LEN),
                lifetime_us: u32_at(p, 2 * NONCE_LEN + 4),
            }),
        };
        Ok(Message { header, body })
    }
}

impl Message {
    /// A message of `body` with `header`.
    pub const fn new(header: Header, body: Body) -> Self {
        Message { header, body }
    }

    /// Its length on the wire, bytes.
    pub const fn encoded_len(&self) -> usize {
        self.body.message_type().wire_len()
    }

    /// The key it must be sealed with.
    ///
    /// Errors: its type cannot have its session (see [`key_class`]).
    pub fn key_class(&self) -> Result<KeyClass, EncodeError> {
        let ty = self.body.message_type();
        key_class(ty, self.header.session).ok_or(EncodeError::BadSession {
            ty,
            session: self.header.session,
        })
    }

    /// Writes the message, sealed with `key`, into the start of `out`;
    /// returns its length. The caller picks `key` by
    /// [`Message::key_class`].
    ///
    /// Errors: `out` is too small; a set-point or status holds a
    /// non-finite number; the type cannot have this session.
    pub fn encode(&self, key: &MacKey, out: &mut [u8]) -> Result<usize, EncodeError> {
        let ty = self.body.message_type();
        let len = ty.wire_len();
        if out.len() < len {
            return Err(EncodeError::BufferTooSmall {
                needed: len,
                available: out.len(),
            });
        }
        self.key_class()?;
        match &self.body {
            Body::SetPoint(sp) if !finite3(&sp.value) => {
                return Err(EncodeError::NonFinite {
                    field: "set-point value",
                });
            }
            Body::Status(st) if !finite3(&st.position) => {
                return Err(EncodeError::NonFinite {
                    field: "status position",
                });
            }
            Body::Status(st) if !finite3(&st.velocity) => {
                return Err(EncodeError::NonFinite {
                    field: "status velocity",
                });
            }
            _ => {}
        }
        let out = &mut out[..len];
        out.fill(0);
        out[0..4].copy_from_slice(&MAGIC);
        out[4] = VERSION;
        out[5] = ty as u8;
        // Every length fits: the largest message is 112 bytes.
        out[6..8].copy_from_slice(&(len as u16).to_le_bytes());
        out[8..12].copy_from_slice(&self.header.session.to_le_bytes());
        out[12..20].copy_from_slice(&self.header.sequence.to_le_bytes());
        out[20..28].copy_from_slice(&self.header.timestamp_ns.to_le_bytes());
        let p = &mut out[HEADER_LEN..len - TAG_LEN];
        match &self.body {
            Body::SetPoint(sp) => {
                p[0] = sp.kind as u8;
                put_f64s(&mut p[4..28], &sp.value);
            }
            Body::Heartbeat => {}
            Body::Stop(reason) => p[0] = *reason as u8,
            Body::Status(st) => {
                p[0..8].copy_from_slice(&st.applied_sequence.to_le_bytes());
                p[8] = st.state as u8;
                p[12..16].copy_from_slice(&st.watchdog_us.to_le_bytes());
                p[16..20].copy_from_slice(&st.rejected.to_le_bytes());
                put_f64s(&mut p[20..44], &st.position);
                put_f64s(&mut p[44..68], &st.velocity);
            }
            Body::Hello(h) => p.copy_from_slice(&h.host_nonce),
            Body::Challenge(c) => {
                p[..NONCE_LEN].copy_from_slice(&c.host_nonce);
                p[NONCE_LEN..2 * NONCE_LEN].copy_from_slice(&c.receiver_nonce);
                p[2 * NONCE_LEN..2 * NONCE_LEN + 4].copy_from_slice(&c.watchdog_us.to_le_bytes());
                p[2 * NONCE_LEN + 4..].copy_from_slice(&c.lifetime_us.to_le_bytes());
            }
        }
        let tag = key.tag(&out[..len - TAG_LEN]);
        out[len - TAG_LEN..].copy_from_slice(&tag);
        Ok(len)
    }

    /// Checks a whole datagram's structure, in this order: at least a
    /// header and a tag, magic, version, type, length field and datagram
    /// size against the type's fixed size, the type's session rule. The
    /// tag and the fields are [`Sealed::verify`]'s.
    pub fn open(bytes: &[u8]) -> Result<Sealed<'_>, DecodeError> {
        let min = HEADER_LEN + TAG_LEN;
        if bytes.len() < min {
            return Err(DecodeError::TooShort {
                len: bytes.len(),
                min,
            });
        }
        if bytes[0..4] != MAGIC {
            return Err(DecodeError::BadMagic {
                found: [bytes[0], bytes[1], bytes[2], bytes[3]],
            });
        }
        if bytes[4] != VERSION {
            return Err(DecodeError::UnsupportedVersion { found: bytes[4] });
        }
        let ty =
            MessageType::from_byte(bytes[5]).ok_or(DecodeError::UnknownType { found: bytes[5] })?;
        let field = usize::from(u16_at(bytes, 6));
        let len = ty.wire_len();
        if field != len || bytes.len() != len {
            return Err(DecodeError::BadLength {
                ty,
                expected: len,
                field,
                got: bytes.len(),
            });
        }
        let session = u32_at(bytes, 8);
        let key_class = key_class(ty, session).ok_or(DecodeError::BadSession { ty, session })?;
        Ok(Sealed {
            bytes,
            ty,
            key_class,
        })
    }

    /// [`Message::open`] then [`Sealed::verify`] with `key`.
    pub fn decode(bytes: &[u8], key: &MacKey) -> Result<Message, DecodeError> {
        Message::open(bytes)?.verify(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PSK: Psk = Psk::new([0x42; KEY_LEN]);

    fn keys() -> SessionKeys {
        PSK.session_keys(&[1; NONCE_LEN], &[2; NONCE_LEN], 7)
    }

    fn header() -> Header {
        Header {
            session: 7,
            sequence: 42,
            timestamp_ns: 1_000_000,
        }
    }

    fn key_for(m: &Message) -> MacKey {
        match m.key_class().unwrap() {
            KeyClass::Handshake => PSK.handshake_key(),
            KeyClass::HostToReceiver => keys().host_to_receiver,
            KeyClass::ReceiverToHost => keys().receiver_to_host,
        }
    }

    fn encode(m: &Message) -> ([u8; MAX_MESSAGE_LEN], usize) {
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&key_for(m), &mut buf).unwrap();
        (buf, n)
    }

    fn set_point() -> Message {
        Message::new(
            header(),
            Body::SetPoint(SetPoint {
                kind: SetPointKind::Velocity,
                value: [0.01, 0.02, -0.03],
            }),
        )
    }

    #[test]
    fn keying_with_the_padded_block_is_keying_with_the_key() {
        // RFC 2104: a key shorter than the block is zero-padded to it.
        let key = [0x5a; 32];
        let mut reference = <HmacSha256 as KeyInit>::new_from_slice(&key).unwrap();
        reference.update(b"libtactile");
        let reference: [u8; 32] = reference.finalize().into_bytes().into();
        assert_eq!(hmac(&key, &[b"lib", b"tactile"]), reference);
    }

    #[test]
    fn every_type_round_trips_at_its_length() {
        let sess = |body| Message::new(header(), body);
        let outside = |body| {
            Message::new(
                Header {
                    session: NO_SESSION,
                    ..header()
                },
                body,
            )
        };
        let messages = [
            sess(Body::SetPoint(SetPoint {
                kind: SetPointKind::DeltaPose,
                value: [1e-4, -2.5e-4, 0.0],
            })),
            sess(Body::Heartbeat),
            sess(Body::Stop(StopReason::Shutdown)),
            outside(Body::Stop(StopReason::Fault)),
            sess(Body::Status(Status {
                applied_sequence: 41,
                state: ReceiverState::SetPointExpired,
                watchdog_us: 50_000,
                rejected: 3,
                position: [0.1, 0.2, 0.3],
                velocity: [-0.0, 0.0, 1e-9],
            })),
            outside(Body::Hello(Hello {
                host_nonce: [9; NONCE_LEN],
            })),
            sess(Body::Challenge(Challenge {
                host_nonce: [9; NONCE_LEN],
                receiver_nonce: [3; NONCE_LEN],
                watchdog_us: 50_000,
                lifetime_us: 40_000,
            })),
        ];
        for m in messages {
            let (buf, n) = encode(&m);
            assert_eq!(n, m.body.message_type().wire_len());
            let back = Message::decode(&buf[..n], &key_for(&m)).unwrap();
            assert_eq!(back, m);
            let (again, n2) = encode(&back);
            assert_eq!(buf[..n], again[..n2]);
        }
        assert_eq!(MessageType::SetPoint.wire_len(), 72);
        assert_eq!(MessageType::Heartbeat.wire_len(), 44);
        assert_eq!(MessageType::Stop.wire_len(), 48);
        assert_eq!(MessageType::Hello.wire_len(), 60);
        assert_eq!(MessageType::Challenge.wire_len(), 84);
        assert_eq!(MAX_MESSAGE_LEN, 112);
    }

    #[test]
    fn every_single_bit_flip_is_refused() {
        let m = set_point();
        let (buf, n) = encode(&m);
        let key = key_for(&m);
        for bit in 0..n * 8 {
            let mut b = buf;
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(
                Message::decode(&b[..n], &key).is_err(),
                "bit {bit} accepted"
            );
        }
    }

    #[test]
    fn a_message_under_another_key_is_refused() {
        let m = set_point();
        let (buf, n) = encode(&m);
        let wrong = [
            // The other direction of the same session (a reflected message).
            keys().receiver_to_host,
            // Another session of the same key: other nonces, same number.
            PSK.session_keys(&[1; NONCE_LEN], &[5; NONCE_LEN], 7)
                .host_to_receiver,
            // Another robot's key.
            Psk::new([0x43; KEY_LEN])
                .session_keys(&[1; NONCE_LEN], &[2; NONCE_LEN], 7)
                .host_to_receiver,
            PSK.handshake_key(),
        ];
        for key in wrong {
            assert_eq!(Message::decode(&buf[..n], &key), Err(DecodeError::BadTag));
        }
        assert!(Message::decode(&buf[..n], &keys().host_to_receiver).is_ok());
    }

    #[test]
    fn each_type_has_its_key_and_session_rule() {
        use KeyClass::*;
        use MessageType::*;
        assert_eq!(key_class(Hello, NO_SESSION), Some(Handshake));
        assert_eq!(key_class(Hello, 7), None);
        assert_eq!(key_class(Challenge, 7), Some(Handshake));
        assert_eq!(key_class(Challenge, NO_SESSION), None);
        assert_eq!(key_class(Stop, NO_SESSION), Some(Handshake));
        assert_eq!(key_class(Stop, 7), Some(HostToReceiver));
        assert_eq!(key_class(SetPoint, 7), Some(HostToReceiver));
        assert_eq!(key_class(SetPoint, NO_SESSION), None);
        assert_eq!(key_class(Heartbeat, NO_SESSION), None);
        assert_eq!(key_class(Status, 7), Some(ReceiverToHost));
        assert_eq!(key_class(Status, NO_SESSION), None);
        let m = Message::new(
            Header {
                session: NO_SESSION,
                ..header()
            },
            Body::Heartbeat,
        );
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        assert_eq!(
            m.encode(&PSK.handshake_key(), &mut buf),
            Err(EncodeError::BadSession {
                ty: MessageType::Heartbeat,
                session: 0
            })
        );
    }

    #[test]
    fn refusals_are_typed() {
        let m = Message::new(header(), Body::Heartbeat);
        let (buf, n) = encode(&m);
        let key = key_for(&m);
        assert!(matches!(
            Message::decode(&buf[..10], &key),
            Err(DecodeError::TooShort { len: 10, .. })
        ));
        let mut b = buf;
        b[0] = b'X';
        assert!(matches!(
            Message::decode(&b[..n], &key),
            Err(DecodeError::BadMagic { .. })
        ));
        let mut b = buf;
        b[4] = 1;
        assert_eq!(
            Message::decode(&b[..n], &key),
            Err(DecodeError::UnsupportedVersion { found: 1 })
        );
        let mut b = buf;
        b[5] = 9;
        assert_eq!(
            Message::decode(&b[..n], &key),
            Err(DecodeError::UnknownType { found: 9 })
        );
        // One byte too many: the datagram must be exactly the message.
        assert!(matches!(
            Message::decode(&buf[..n + 1], &key),
            Err(DecodeError::BadLength { got: 45, .. })
        ));
        let mut b = buf;
        b[8..12].copy_from_slice(&0u32.to_le_bytes());
        assert_eq!(
            Message::decode(&b[..n], &key),
            Err(DecodeError::BadSession {
                ty: MessageType::Heartbeat,
                session: 0
            })
        );
        let mut b = buf;
        b[n - 1] ^= 0xff;
        assert_eq!(Message::decode(&b[..n], &key), Err(DecodeError::BadTag));
    }

    #[test]
    fn non_finite_values_are_refused_both_ways() {
        let mut m = Message::new(
            header(),
            Body::SetPoint(SetPoint {
                kind: SetPointKind::Velocity,
                value: [0.0, f64::NAN, 0.0],
            }),
        );
        let key = key_for(&m);
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        assert_eq!(
            m.encode(&key, &mut buf),
            Err(EncodeError::NonFinite {
                field: "set-point value"
            })
        );
        // Hand-build the same bytes with a valid tag: decode refuses them.
        m.body = Body::SetPoint(SetPoint {
            kind: SetPointKind::Velocity,
            value: [0.0, 1.0, 0.0],
        });
        let n = m.encode(&key, &mut buf).unwrap();
        buf[HEADER_LEN + 12..HEADER_LEN + 20].copy_from_slice(&f64::INFINITY.to_le_bytes());
        let tag = key.tag(&buf[..n - TAG_LEN]);
        buf[n - TAG_LEN..n].copy_from_slice(&tag);
        assert_eq!(
            Message::decode(&buf[..n], &key),
            Err(DecodeError::NonFinite {
                field: "set-point value"
            })
        );
    }

    #[test]
    fn a_small_buffer_is_an_error_not_a_panic() {
        let m = Message::new(header(), Body::Heartbeat);
        let mut small = [0u8; 43];
        assert_eq!(
            m.encode(&key_for(&m), &mut small),
            Err(EncodeError::BufferTooSmall {
                needed: 44,
                available: 43
            })
        );
    }

    #[test]
    fn keys_read_and_write_as_hex_and_never_print() {
        let text = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1F\n";
        let key = Psk::from_hex(text).unwrap();
        assert_eq!(key.bytes()[31], 0x1f);
        let mut out = [0u8; 64];
        key.write_hex(&mut out);
        assert_eq!(&out[..], text.trim().to_ascii_lowercase().as_bytes());
        assert_eq!(Psk::from_hex("abc"), Err(KeyError::Length { digits: 3 }));
        let mut bad = [b'0'; 64];
        bad[17] = b'g';
        assert_eq!(
            Psk::from_hex(core::str::from_utf8(&bad).unwrap()),
            Err(KeyError::NotHex { at: 17 })
        );
        let mut s = [0u8; 16];
        let shown = {
            use core::fmt::Write;
            struct Buf<'a>(&'a mut [u8], usize);
            impl Write for Buf<'_> {
                fn write_str(&mut self, t: &str) -> core::fmt::Result {
                    let end = self.1 + t.len();
                    self.0
                        .get_mut(self.1..end)
                        .ok_or(core::fmt::Error)?
                        .copy_from_slice(t.as_bytes());
                    self.1 = end;
                    Ok(())
                }
            }
            let mut b = Buf(&mut s, 0);
            write!(b, "{key:?}").unwrap();
            b.1
        };
        assert_eq!(&s[..shown], b"Psk(..)");
    }
}
