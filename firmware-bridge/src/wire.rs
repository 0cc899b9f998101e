//! The wire format: fixed-size little-endian messages with a CRC-32C.
//!
//! Every message is a 28-byte header, a payload whose size is fixed by the
//! message type, and a 4-byte CRC-32C (Castagnoli) of everything before
//! it. One message per UDP datagram, and the datagram is exactly the
//! message: trailing bytes are an error. `firmware-bridge/README.md` has
//! the byte-by-byte tables and test vectors.
//!
//! [`Message::decode`] never panics: it returns a typed [`DecodeError`]
//! for any input it refuses, and whatever it accepts re-encodes to the
//! same bytes (reserved bytes must be zero, enums must be known values,
//! floats must be finite). [`Message::encode`] refuses what decode would
//! refuse, so anything sent can be received.

use crc::{CRC_32_ISCSI, Crc};

/// First four bytes of every message: `TCTB`.
pub const MAGIC: [u8; 4] = *b"TCTB";

/// The protocol version this code speaks.
pub const VERSION: u8 = 1;

/// Bytes of the common header.
pub const HEADER_LEN: usize = 28;

/// Bytes of the CRC trailer.
pub const CRC_LEN: usize = 4;

/// The largest message, bytes (a status).
pub const MAX_MESSAGE_LEN: usize = MessageType::Status.wire_len();

/// CRC-32C (Castagnoli; `crc` calls it CRC-32/ISCSI): poly 0x1EDC6F41,
/// reflected, init and xorout 0xFFFFFFFF, check value 0xE3069283.
pub const CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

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
}

impl MessageType {
    /// The type with wire value `byte`.
    pub const fn from_byte(byte: u8) -> Option<MessageType> {
        match byte {
            1 => Some(MessageType::SetPoint),
            2 => Some(MessageType::Heartbeat),
            3 => Some(MessageType::Stop),
            4 => Some(MessageType::Status),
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
        }
    }

    /// Whole-message bytes of this type (header, payload, CRC).
    pub const fn wire_len(self) -> usize {
        HEADER_LEN + self.payload_len() + CRC_LEN
    }
}

/// The header fields a sender chooses (magic, version, type and length
/// follow from the message).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Header {
    /// The sender's session: chosen at start-up, constant while it runs.
    /// A receiver switches to a new session only when it is not moving.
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
    /// A Cartesian velocity, m/s, held until the next set-point.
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
    /// Stopped: no valid set-point or heartbeat within the watchdog period.
    StoppedByWatchdog = 2,
    /// Stopped by an explicit stop message.
    StoppedByCommand = 3,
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
}

impl Body {
    /// Its message type.
    pub const fn message_type(&self) -> MessageType {
        match self {
            Body::SetPoint(_) => MessageType::SetPoint,
            Body::Heartbeat => MessageType::Heartbeat,
            Body::Stop(_) => MessageType::Stop,
            Body::Status(_) => MessageType::Status,
        }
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
    /// Shorter than a header and a CRC.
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
    #[error("protocol version {found}, this receiver speaks {VERSION}")]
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
    /// The CRC does not match the contents.
    #[error("CRC-32C {found:#010x}, contents give {computed:#010x}")]
    BadCrc {
        /// The trailer.
        found: u32,
        /// Computed over the message.
        computed: u32,
    },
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

impl Message {
    /// A message of `body` with `header`.
    pub const fn new(header: Header, body: Body) -> Self {
        Message { header, body }
    }

    /// Its length on the wire, bytes.
    pub const fn encoded_len(&self) -> usize {
        self.body.message_type().wire_len()
    }

    /// Writes the message into the start of `out`; returns its length.
    ///
    /// Errors: `out` is too small; a set-point or status holds a
    /// non-finite number.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let ty = self.body.message_type();
        let len = ty.wire_len();
        if out.len() < len {
            return Err(EncodeError::BufferTooSmall {
                needed: len,
                available: out.len(),
            });
        }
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
        // Every length fits: the largest message is 100 bytes.
        out[6..8].copy_from_slice(&(len as u16).to_le_bytes());
        out[8..12].copy_from_slice(&self.header.session.to_le_bytes());
        out[12..20].copy_from_slice(&self.header.sequence.to_le_bytes());
        out[20..28].copy_from_slice(&self.header.timestamp_ns.to_le_bytes());
        let p = &mut out[HEADER_LEN..len - CRC_LEN];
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
        }
        let crc = CRC.checksum(&out[..len - CRC_LEN]);
        out[len - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
        Ok(len)
    }

    /// Reads one message from a whole datagram.
    ///
    /// Checks, in this order: length at least a header and CRC, magic,
    /// version, type, length field and datagram size against the type's
    /// fixed size, CRC, then the payload's fields (reserved bytes zero,
    /// known enum values, finite numbers).
    pub fn decode(bytes: &[u8]) -> Result<Message, DecodeError> {
        let min = HEADER_LEN + CRC_LEN;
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
        let found = u32_at(bytes, len - CRC_LEN);
        let computed = CRC.checksum(&bytes[..len - CRC_LEN]);
        if found != computed {
            return Err(DecodeError::BadCrc { found, computed });
        }
        let header = Header {
            session: u32_at(bytes, 8),
            sequence: u64_at(bytes, 12),
            timestamp_ns: u64_at(bytes, 20),
        };
        let p = &bytes[HEADER_LEN..len - CRC_LEN];
        let body = match ty {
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
        };
        Ok(Message { header, body })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            session: 7,
            sequence: 42,
            timestamp_ns: 1_000_000,
        }
    }

    fn encode(m: &Message) -> ([u8; MAX_MESSAGE_LEN], usize) {
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&mut buf).unwrap();
        (buf, n)
    }

    #[test]
    fn crc_is_crc32c() {
        assert_eq!(CRC.checksum(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn every_type_round_trips_at_its_length() {
        let bodies = [
            Body::SetPoint(SetPoint {
                kind: SetPointKind::DeltaPose,
                value: [1e-4, -2.5e-4, 0.0],
            }),
            Body::Heartbeat,
            Body::Stop(StopReason::Shutdown),
            Body::Status(Status {
                applied_sequence: 41,
                state: ReceiverState::StoppedByWatchdog,
                watchdog_us: 50_000,
                rejected: 3,
                position: [0.1, 0.2, 0.3],
                velocity: [-0.0, 0.0, 1e-9],
            }),
        ];
        for body in bodies {
            let m = Message::new(header(), body);
            let (buf, n) = encode(&m);
            assert_eq!(n, body.message_type().wire_len());
            let back = Message::decode(&buf[..n]).unwrap();
            assert_eq!(back, m);
            let (again, n2) = encode(&back);
            assert_eq!(buf[..n], again[..n2]);
        }
        assert_eq!(MessageType::SetPoint.wire_len(), 60);
        assert_eq!(MessageType::Heartbeat.wire_len(), 32);
        assert_eq!(MessageType::Stop.wire_len(), 36);
        assert_eq!(MAX_MESSAGE_LEN, 100);
    }

    #[test]
    fn every_single_bit_flip_is_refused() {
        let m = Message::new(
            header(),
            Body::SetPoint(SetPoint {
                kind: SetPointKind::Velocity,
                value: [0.01, 0.02, -0.03],
            }),
        );
        let (buf, n) = encode(&m);
        for bit in 0..n * 8 {
            let mut b = buf;
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(Message::decode(&b[..n]).is_err(), "bit {bit} accepted");
        }
    }

    #[test]
    fn refusals_are_typed() {
        let m = Message::new(header(), Body::Heartbeat);
        let (buf, n) = encode(&m);
        assert!(matches!(
            Message::decode(&buf[..10]),
            Err(DecodeError::TooShort { len: 10, .. })
        ));
        let mut b = buf;
        b[0] = b'X';
        assert!(matches!(
            Message::decode(&b[..n]),
            Err(DecodeError::BadMagic { .. })
        ));
        let mut b = buf;
        b[4] = 2;
        assert_eq!(
            Message::decode(&b[..n]),
            Err(DecodeError::UnsupportedVersion { found: 2 })
        );
        let mut b = buf;
        b[5] = 9;
        assert_eq!(
            Message::decode(&b[..n]),
            Err(DecodeError::UnknownType { found: 9 })
        );
        // One byte too many: the datagram must be exactly the message.
        assert!(matches!(
            Message::decode(&buf[..n + 1]),
            Err(DecodeError::BadLength { got: 33, .. })
        ));
        let mut b = buf;
        b[n - 1] ^= 0xff;
        assert!(matches!(
            Message::decode(&b[..n]),
            Err(DecodeError::BadCrc { .. })
        ));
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
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        assert_eq!(
            m.encode(&mut buf),
            Err(EncodeError::NonFinite {
                field: "set-point value"
            })
        );
        // Hand-build the same bytes with a valid CRC: decode refuses them.
        m.body = Body::SetPoint(SetPoint {
            kind: SetPointKind::Velocity,
            value: [0.0, 1.0, 0.0],
        });
        let n = m.encode(&mut buf).unwrap();
        buf[HEADER_LEN + 12..HEADER_LEN + 20].copy_from_slice(&f64::INFINITY.to_le_bytes());
        let crc = CRC.checksum(&buf[..n - CRC_LEN]);
        buf[n - CRC_LEN..n].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(
            Message::decode(&buf[..n]),
            Err(DecodeError::NonFinite {
                field: "set-point value"
            })
        );
    }

    #[test]
    fn a_small_buffer_is_an_error_not_a_panic() {
        let m = Message::new(header(), Body::Heartbeat);
        let mut small = [0u8; 31];
        assert_eq!(
            m.encode(&mut small),
            Err(EncodeError::BufferTooSmall {
                needed: 32,
                available: 31
            })
        );
    }
}
