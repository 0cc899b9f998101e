//! The receiver's side of sessions: the handshake, which key each
//! datagram is verified with, and the [`Acceptor`]'s sequence and age rules,
//! without I/O, allocation or a clock of its own (firmware runs the same
//! code; the reference receiver wraps it).
//!
//! A [`Responder`] holds the pre-shared key, the current session and at
//! most one open challenge. [`Responder::receive`] takes one datagram and
//! either refuses it (a typed [`Refusal`], nothing changed) or says what
//! to do ([`Accepted`]). A datagram whose tag does not verify never changes
//! anything: not the session, the open challenge, the sequence or the
//! clock-offset estimate.

use crate::accept::{Acceptor, Reject};
use crate::wire::{
    Body, Challenge, DecodeError, Header, Hello, KeyClass, MAX_MESSAGE_LEN, MacKey, Message,
    MessageType, NO_SESSION, NONCE_LEN, Psk, SessionKeys, Status,
};

/// Fresh random bytes for a challenge: a nonce and a session number.
pub const CHALLENGE_RANDOM_LEN: usize = NONCE_LEN + 4;

/// Why a datagram is not acted on. Nothing changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Refusal {
    /// Not a message, or its tag does not verify.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// A message only a receiver sends (a status, a challenge).
    #[error("a {0:?} is sent by receivers, not to them")]
    Direction(MessageType),
    /// Of a session that is neither the current one nor the open
    /// challenge's (there is no key for it: an old session's datagram).
    #[error("session {0:#x} is not open here")]
    UnknownSession(u32),
    /// The first message of a new session while the robot moves under
    /// the current one (a host never takes over a moving robot).
    #[error("session {new:#x} may not take over while session {current:#x} moves the robot")]
    Busy {
        /// The session that asked.
        new: u32,
        /// The one moving the robot.
        current: u32,
    },
    /// The sequence or age rules refused it.
    #[error(transparent)]
    Rejected(#[from] Reject),
}

/// What an accepted datagram asks of the receiver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Accepted {
    /// A hello: answer its sender with [`Responder::challenge`].
    Hello,
    /// A message of the current session (perhaps the first, which began
    /// it): act on it, answer its sender with a status. `age_ns`: its
    /// estimated age.
    Session {
        /// The message.
        message: Message,
        /// Its estimated age, ns.
        age_ns: u64,
        /// It began the session.
        began: bool,
    },
    /// A stop from outside the session (sealed with the handshake key, or
    /// of the open challenge's session): obey it, tell the session's host.
    StopFromOutside,
}

#[derive(Debug, Clone)]
struct Session {
    id: u32,
    keys: SessionKeys,
}

#[derive(Debug, Clone)]
struct Pending {
    session: Session,
    host_nonce: [u8; NONCE_LEN],
    receiver_nonce: [u8; NONCE_LEN],
    issued_ns: u64,
}

/// The receiver's session state.
#[derive(Debug, Clone)]
pub struct Responder {
    psk: Psk,
    handshake_key: MacKey,
    current: Option<Session>,
    pending: Option<Pending>,
    acceptor: Acceptor,
    handshake_timeout_ns: u64,
    status_sequence: u64,
}

impl Responder {
    /// Holds `psk`; refuses set-points and heartbeats older than
    /// `max_age_ns`; keeps a challenge open for `handshake_timeout_ns`.
    pub fn new(psk: Psk, max_age_ns: u64, handshake_timeout_ns: u64) -> Self {
        Responder {
            handshake_key: psk.handshake_key(),
            psk,
            current: None,
            pending: None,
            acceptor: Acceptor::new(max_age_ns),
            handshake_timeout_ns,
            status_sequence: 0,
        }
    }

    /// The current session.
    pub fn session(&self) -> Option<u32> {
        self.current.as_ref().map(|s| s.id)
    }

    /// The open challenge's session.
    pub fn pending_session(&self) -> Option<u32> {
        self.pending.as_ref().map(|p| p.session.id)
    }

    /// The sequence and clock-offset state of the current session.
    pub fn acceptor(&self) -> &Acceptor {
        &self.acceptor
    }

    /// Decides on one datagram arrived at `now_ns`. `moving`: the robot is
    /// following the current session now. `random` fills fresh random
    /// bytes when a hello opens a challenge.
    ///
    /// Errors: a [`Refusal`]; nothing changed.
    pub fn receive(
        &mut self,
        bytes: &[u8],
        now_ns: u64,
        moving: bool,
        random: impl FnOnce(&mut [u8; CHALLENGE_RANDOM_LEN]),
    ) -> Result<Accepted, Refusal> {
        let sealed = Message::open(bytes)?;
        let ty = sealed.message_type();
        if matches!(ty, MessageType::Status | MessageType::Challenge) {
            return Err(Refusal::Direction(ty));
        }
        // The key by what the datagram claims; only a verified tag makes
        // any of it true.
        let session = sealed.session();
        let (message, pending) = match sealed.key_class() {
            KeyClass::Handshake => (sealed.verify(&self.handshake_key)?, false),
            KeyClass::HostToReceiver => match (&self.current, &self.pending) {
                (Some(s), _) if s.id == session => {
                    (sealed.verify(&s.keys.host_to_receiver)?, false)
                }
                (_, Some(p)) if p.session.id == session => {
                    (sealed.verify(&p.session.keys.host_to_receiver)?, true)
                }
                _ => return Err(Refusal::UnknownSession(session)),
            },
            KeyClass::ReceiverToHost => return Err(Refusal::Direction(ty)),
        };
        match message.body {
            Body::Hello(hello) => {
                self.hello(&hello, now_ns, random);
                return Ok(Accepted::Hello);
            }
            // Stopping is always safe: any holder of the key may. (A
            // replayed one can only stop the robot, never move it.)
            Body::Stop(_) if message.header.session == NO_SESSION || pending => {
                return Ok(Accepted::StopFromOutside);
            }
            _ => {}
        }
        let check_age = !matches!(message.body, Body::Stop(_));
        if !pending {
            let age_ns = self.acceptor.accept(&message.header, now_ns, check_age)?;
            return Ok(Accepted::Session {
                message,
                age_ns,
                began: false,
            });
        }
        if let (true, Some(current)) = (moving, &self.current) {
            return Err(Refusal::Busy {
                new: session,
                current: current.id,
            });
        }
        // The first message of the open challenge's session begins it, if
        // the rules take it (on a fresh acceptor: sequence > 0, age 0).
        let mut acceptor = self.acceptor;
        acceptor.begin(session);
        let age_ns = acceptor.accept(&message.header, now_ns, check_age)?;
        self.acceptor = acceptor;
        self.current = self.pending.take().map(|p| p.session);
        self.status_sequence = 0;
        Ok(Accepted::Session {
            message,
            age_ns,
            began: true,
        })
    }

    /// Opens a challenge for `hello` (the same one again for a repeated
    /// hello while it is open, so a host's retries do not race each other).
    fn hello(
        &mut self,
        hello: &Hello,
        now_ns: u64,
        random: impl FnOnce(&mut [u8; CHALLENGE_RANDOM_LEN]),
    ) {
        if let Some(p) = &self.pending {
            if p.host_nonce == hello.host_nonce
                && now_ns.saturating_sub(p.issued_ns) <= self.handshake_timeout_ns
            {
                return;
            }
        }
        let mut r = [0u8; CHALLENGE_RANDOM_LEN];
        random(&mut r);
        let mut receiver_nonce = [0u8; NONCE_LEN];
        receiver_nonce.copy_from_slice(&r[..NONCE_LEN]);
        let mut id = u32::from_le_bytes([r[16], r[17], r[18], r[19]]);
        // Never "no session", never the current one.
        if id == NO_SESSION || Some(id) == self.session() {
            id = id.wrapping_add(2) | 1;
        }
        self.pending = Some(Pending {
            session: Session {
                id,
                keys: self
                    .psk
                    .session_keys(&hello.host_nonce, &receiver_nonce, id),
            },
            host_nonce: hello.host_nonce,
            receiver_nonce,
            issued_ns: now_ns,
        });
    }

    /// Closes an open challenge older than the handshake timeout.
    pub fn expire(&mut self, now_ns: u64) {
        if let Some(p) = &self.pending {
            if now_ns.saturating_sub(p.issued_ns) > self.handshake_timeout_ns {
                self.pending = None;
            }
        }
    }

    /// Writes the open challenge into `out` (stating the receiver's
    /// `watchdog_us` and set-point `lifetime_us`); returns its length (0:
    /// none open).
    pub fn challenge(
        &self,
        now_ns: u64,
        watchdog_us: u32,
        lifetime_us: u32,
        out: &mut [u8; MAX_MESSAGE_LEN],
    ) -> usize {
        let Some(p) = &self.pending else { return 0 };
        let m = Message::new(
            Header {
                session: p.session.id,
                sequence: 0,
                timestamp_ns: now_ns,
            },
            Body::Challenge(Challenge {
                host_nonce: p.host_nonce,
                receiver_nonce: p.receiver_nonce,
                watchdog_us,
                lifetime_us,
            }),
        );
        // Cannot fail: the buffer is the largest message, the session is
        // not NO_SESSION.
        m.encode(&self.handshake_key, out).unwrap_or(0)
    }

    /// Writes `status` at `now_ns`, sealed for the current session's host,
    /// into `out`; returns its length (0: no session, or a non-finite
    /// number in it).
    pub fn status(
        &mut self,
        now_ns: u64,
        status: Status,
        out: &mut [u8; MAX_MESSAGE_LEN],
    ) -> usize {
        let Some(s) = &self.current else { return 0 };
        self.status_sequence += 1;
        let m = Message::new(
            Header {
                session: s.id,
                sequence: self.status_sequence,
                timestamp_ns: now_ns,
            },
            Body::Status(status),
        );
        m.encode(&s.keys.receiver_to_host, out).unwrap_or(0)
    }
}
