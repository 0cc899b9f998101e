//! The host's end of the bridge: the handshake, then set-points,
//! heartbeats and stops to one receiver, following its status and
//! reporting the link's state.
//!
//! [`BridgeHost::connect`] is the only call that blocks (the handshake,
//! with a timeout): sends and [`BridgeHost::poll`] are non-blocking, each
//! poll reads a bounded number of datagrams (a flood cannot hold up the
//! control loop), and nothing allocates once the host is built.
//!
//! **Link state** comes from the age of the newest accepted status:
//! [`LinkState::Up`] while it is at most [`HostConfig::degraded_after`]
//! old, [`LinkState::Degraded`] up to [`HostConfig::down_after`], and
//! [`LinkState::Down`] after that or before any status arrived. The
//! receiver answers every message it accepts, so a host that sends at its
//! command rate sees one status per command.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::Duration;
use std::vec::Vec;

use rand::Rng;

use crate::accept::Acceptor;
use crate::clock::monotonic_ns;
use crate::link::{LinkConfig, LinkCounters, LinkError, UdpLink};
use crate::wire::{
    Body, EncodeError, Header, Hello, KeyClass, MAX_MESSAGE_LEN, MacKey, Message, MessageType,
    NO_SESSION, NONCE_LEN, Psk, SessionKeys, SetPoint, Status, StopReason,
};

/// Whether the receiver is answering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkState {
    /// No status for longer than the down threshold, or never.
    Down,
    /// Statuses are late.
    Degraded,
    /// Statuses are fresh.
    Up,
}

/// How the host connects.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostConfig {
    /// The receiver.
    pub peer: SocketAddr,
    /// Local address (default: port 0 on loopback if the peer is loopback,
    /// else on the unspecified address).
    pub bind: SocketAddr,
    /// Who may send statuses (default: the peer only).
    pub allow: Vec<SocketAddr>,
    /// The robot's pre-shared key.
    pub key: Psk,
    /// Status age beyond which the link is degraded.
    pub degraded_after: Duration,
    /// Status age beyond which the link is down.
    pub down_after: Duration,
    /// How many times a stop is sent (each with its own sequence number:
    /// UDP may drop any one of them).
    pub stop_repeats: u32,
    /// Datagrams read per [`BridgeHost::poll`] at most.
    pub max_datagrams_per_poll: usize,
}

impl HostConfig {
    /// Defaults for `peer` with `key`: degraded after 50 ms, down after
    /// 200 ms, stops sent three times, 32 datagrams per poll.
    pub fn new(peer: SocketAddr, key: Psk) -> Self {
        let ip = match peer.ip() {
            IpAddr::V4(ip) if ip.is_loopback() => IpAddr::V4(Ipv4Addr::LOCALHOST),
            IpAddr::V6(ip) if ip.is_loopback() => IpAddr::V6(Ipv6Addr::LOCALHOST),
            IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        HostConfig {
            peer,
            bind: SocketAddr::new(ip, 0),
            allow: std::vec![peer],
            key,
            degraded_after: Duration::from_millis(50),
            down_after: Duration::from_millis(200),
            stop_repeats: 3,
            max_datagrams_per_poll: 32,
        }
    }
}

/// What can go wrong on the host's side.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HostError {
    /// The socket failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A message could not be encoded (a non-finite set-point).
    #[error("cannot encode: {0}")]
    Encode(#[from] EncodeError),
    /// The receiver did not complete the handshake.
    #[error(
        "no {what} from {peer} within {waited_ms} ms (is it running, and does it hold the same key?)"
    )]
    NoAnswer {
        /// The receiver.
        peer: SocketAddr,
        /// What was missing: a challenge, or the first status.
        what: &'static str,
        /// How long the host waited.
        waited_ms: u64,
    },
    /// A set-point, heartbeat or session stop before [`BridgeHost::connect`].
    #[error("not connected: the handshake with {peer} has not completed")]
    NotConnected {
        /// The receiver.
        peer: SocketAddr,
    },
}

/// The newest status and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusReading {
    /// Its header (the session, the receiver's sequence and clock).
    pub header: Header,
    /// The status.
    pub status: Status,
    /// Arrival, host clock ([`monotonic_ns`]), ns.
    pub received_ns: u64,
}

/// The host's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HostCounters {
    /// The socket's (sent, dropped, foreign, ...).
    pub link: LinkCounters,
    /// Statuses accepted.
    pub statuses: u64,
    /// Datagrams from the peer that did not decode, did not verify, or
    /// were not for this host (another session, a host's message type).
    pub rejected_decode: u64,
    /// Statuses older than the newest accepted (duplicates, reordering).
    pub rejected_sequence: u64,
    /// Changes of link state.
    pub state_changes: u64,
}

/// A change of link state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// The state before.
    pub from: LinkState,
    /// The state after.
    pub to: LinkState,
    /// When it was noticed, host clock, ns.
    pub at_ns: u64,
}

/// The session the handshake set up.
#[derive(Debug, Clone)]
struct Session {
    id: u32,
    keys: SessionKeys,
}

/// The host's end of one bridge link.
#[derive(Debug)]
pub struct BridgeHost {
    config: HostConfig,
    handshake_key: MacKey,
    link: UdpLink,
    session: Option<Session>,
    /// The hello's nonce while a handshake is under way.
    hello_nonce: Option<[u8; NONCE_LEN]>,
    /// The receiver's watchdog and set-point lifetime, from its challenge.
    receiver_timing: Option<(Duration, Duration)>,
    sequence: u64,
    acceptor: Acceptor,
    latest: Option<StatusReading>,
    state: LinkState,
    last_transition: Option<Transition>,
    last_set_point: Option<(Header, SetPoint)>,
    counters: HostCounters,
    out: [u8; MAX_MESSAGE_LEN],
    inbuf: [u8; MAX_MESSAGE_LEN + 1],
}

impl BridgeHost {
    /// Binds the host's socket (non-blocking, DSCP EF, allow-list); not
    /// connected yet.
    ///
    /// Errors: the socket cannot be made or bound.
    pub fn bind(config: HostConfig) -> Result<Self, HostError> {
        let link = UdpLink::bind(&LinkConfig::new(config.bind, config.allow.clone()))?;
        Ok(BridgeHost {
            handshake_key: config.key.handshake_key(),
            config,
            link,
            session: None,
            hello_nonce: None,
            receiver_timing: None,
            sequence: 0,
            // Statuses are not age-checked: only their order matters.
            acceptor: Acceptor::new(u64::MAX),
            latest: None,
            state: LinkState::Down,
            last_transition: None,
            last_set_point: None,
            counters: HostCounters::default(),
            out: [0; MAX_MESSAGE_LEN],
            inbuf: [0; MAX_MESSAGE_LEN + 1],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &HostConfig {
        &self.config
    }

    /// The local address.
    pub fn local_addr(&self) -> SocketAddr {
        self.link.local_addr()
    }

    /// The socket (its TOS, counters).
    pub fn link(&self) -> &UdpLink {
        &self.link
    }

    /// The session, once connected.
    pub fn session(&self) -> Option<u32> {
        self.session.as_ref().map(|s| s.id)
    }

    /// The receiver's watchdog period and velocity set-point lifetime, as
    /// its challenge stated them.
    pub fn receiver_timing(&self) -> Option<(Duration, Duration)> {
        self.receiver_timing
    }

    /// Counters.
    pub fn counters(&self) -> HostCounters {
        HostCounters {
            link: self.link.counters(),
            ..self.counters
        }
    }

    /// The link state as of the last [`BridgeHost::poll`].
    pub fn link_state(&self) -> LinkState {
        self.state
    }

    /// The last change of link state.
    pub fn last_transition(&self) -> Option<Transition> {
        self.last_transition
    }

    /// The newest accepted status.
    pub fn latest(&self) -> Option<&StatusReading> {
        self.latest.as_ref()
    }

    /// The last set-point sent, with its header.
    pub fn last_set_point(&self) -> Option<(Header, SetPoint)> {
        self.last_set_point
    }

    fn send(&mut self, body: Body) -> Result<Header, HostError> {
        let session = match (&body, &self.session) {
            (Body::Hello(_), _) => NO_SESSION,
            (_, Some(s)) => s.id,
            (Body::Stop(_), None) => NO_SESSION,
            (_, None) => {
                return Err(HostError::NotConnected {
                    peer: self.config.peer,
                });
            }
        };
        let header = Header {
            session,
            sequence: self.sequence + 1,
            timestamp_ns: monotonic_ns(),
        };
        let m = Message::new(header, body);
        let key = match (m.key_class()?, &self.session) {
            (KeyClass::HostToReceiver, Some(s)) => &s.keys.host_to_receiver,
            _ => &self.handshake_key,
        };
        let n = m.encode(key, &mut self.out)?;
        self.sequence += 1;
        self.link.send_to(&self.out[..n], self.config.peer)?;
        Ok(header)
    }

    /// Sends a set-point; returns its header.
    ///
    /// Errors: not connected, or a non-finite value (nothing is sent); the
    /// socket failed.
    pub fn send_set_point(&mut self, set_point: SetPoint) -> Result<Header, HostError> {
        let header = self.send(Body::SetPoint(set_point))?;
        self.last_set_point = Some((header, set_point));
        Ok(header)
    }

    /// Sends a heartbeat: keeps the session (and a delta-pose target)
    /// alive. A velocity set-point still expires at the receiver's
    /// set-point lifetime.
    ///
    /// Errors: not connected; the socket failed.
    pub fn send_heartbeat(&mut self) -> Result<Header, HostError> {
        self.send(Body::Heartbeat)
    }

    /// Sends a stop [`HostConfig::stop_repeats`] times (at least once):
    /// sealed for the session, or, before one, with the handshake key (the
    /// receiver obeys a stop from any holder of the key).
    ///
    /// Errors: the socket failed on every attempt.
    pub fn send_stop(&mut self, reason: StopReason) -> Result<(), HostError> {
        let mut result = Ok(());
        let mut any = false;
        for _ in 0..self.config.stop_repeats.max(1) {
            match self.send(Body::Stop(reason)) {
                Ok(_) => any = true,
                Err(e) => result = Err(e),
            }
        }
        if any { Ok(()) } else { result }
    }

    /// Handles one datagram from the peer.
    fn receive(&mut self, n: usize, now: u64) {
        let bytes = &self.inbuf[..n];
        let Ok(sealed) = Message::open(bytes) else {
            self.counters.rejected_decode += 1;
            return;
        };
        match (sealed.message_type(), &self.session, self.hello_nonce) {
            (MessageType::Challenge, Some(s), _) if sealed.session() == s.id => {
                // The challenge already answered, again (the network or the
                // receiver repeated it).
                self.counters.rejected_sequence += 1;
            }
            (MessageType::Challenge, _, Some(nonce)) => {
                let Ok(Message {
                    header,
                    body: Body::Challenge(c),
                }) = sealed.verify(&self.handshake_key)
                else {
                    self.counters.rejected_decode += 1;
                    return;
                };
                if c.host_nonce != nonce {
                    // An old challenge (an earlier attempt's, or replayed).
                    self.counters.rejected_decode += 1;
                    return;
                }
                let keys =
                    self.config
                        .key
                        .session_keys(&c.host_nonce, &c.receiver_nonce, header.session);
                self.session = Some(Session {
                    id: header.session,
                    keys,
                });
                self.receiver_timing = Some((
                    Duration::from_micros(u64::from(c.watchdog_us)),
                    Duration::from_micros(u64::from(c.lifetime_us)),
                ));
                self.acceptor.begin(header.session);
                self.sequence = 0;
                self.latest = None;
            }
            (MessageType::Status, Some(s), _) if sealed.session() == s.id => {
                match sealed.verify(&s.keys.receiver_to_host) {
                    Ok(Message {
                        header,
                        body: Body::Status(status),
                    }) => match self.acceptor.accept(&header, now, false) {
                        Ok(_) => {
                            self.counters.statuses += 1;
                            self.latest = Some(StatusReading {
                                header,
                                status,
                                received_ns: now,
                            });
                        }
                        Err(_) => self.counters.rejected_sequence += 1,
                    },
                    _ => self.counters.rejected_decode += 1,
                }
            }
            _ => self.counters.rejected_decode += 1,
        }
    }

    /// Reads the datagrams waiting (at most
    /// [`HostConfig::max_datagrams_per_poll`], keeping the newest accepted
    /// status) and updates the link state.
    ///
    /// Errors: the socket failed (the state is still updated).
    pub fn poll(&mut self) -> Result<LinkState, HostError> {
        let mut result = Ok(());
        for _ in 0..self.config.max_datagrams_per_poll.max(1) {
            match self.link.recv(&mut self.inbuf) {
                Ok(Some((n, _))) => self.receive(n, monotonic_ns()),
                Ok(None) => break,
                Err(e) => {
                    result = Err(e.into());
                    break;
                }
            }
        }
        self.update_state(monotonic_ns());
        result.map(|()| self.state)
    }

    fn update_state(&mut self, now_ns: u64) {
        let state = match self.latest {
            None => LinkState::Down,
            Some(r) => {
                let age = now_ns.saturating_sub(r.received_ns);
                if age <= self.config.degraded_after.as_nanos() as u64 {
                    LinkState::Up
                } else if age <= self.config.down_after.as_nanos() as u64 {
                    LinkState::Degraded
                } else {
                    LinkState::Down
                }
            }
        };
        if state != self.state {
            self.counters.state_changes += 1;
            self.last_transition = Some(Transition {
                from: self.state,
                to: state,
                at_ns: now_ns,
            });
            self.state = state;
        }
    }

    /// The handshake (blocking): a hello with a fresh nonce every
    /// `interval` until the receiver's challenge echoes it, then heartbeats
    /// sealed with the new session's keys until the first status, all
    /// within `timeout`. A host connected before starts a new session.
    ///
    /// Errors: no challenge or no status in time (nobody listening, or a
    /// receiver with another key: the two look the same, by design); the
    /// socket failed.
    pub fn connect(
        &mut self,
        timeout: Duration,
        interval: Duration,
    ) -> Result<StatusReading, HostError> {
        let start = monotonic_ns();
        let end = start + timeout.as_nanos() as u64;
        let mut nonce = [0u8; NONCE_LEN];
        rand::rng().fill_bytes(&mut nonce);
        self.session = None;
        self.latest = None;
        self.hello_nonce = Some(nonce);
        let result = self.handshake(nonce, start, end, interval);
        self.hello_nonce = None;
        result
    }

    fn handshake(
        &mut self,
        nonce: [u8; NONCE_LEN],
        start: u64,
        end: u64,
        interval: Duration,
    ) -> Result<StatusReading, HostError> {
        loop {
            if self.session.is_some() {
                self.send_heartbeat()?;
            } else {
                self.send(Body::Hello(Hello { host_nonce: nonce }))?;
            }
            let next = monotonic_ns() + interval.as_nanos() as u64;
            while monotonic_ns() < next.min(end) {
                let had_session = self.session.is_some();
                self.poll()?;
                if let Some(r) = self.latest {
                    return Ok(r);
                }
                if !had_session && self.session.is_some() {
                    // The challenge came: answer it now, not at the next
                    // interval.
                    break;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            if monotonic_ns() >= end {
                return Err(HostError::NoAnswer {
                    peer: self.config.peer,
                    what: if self.session.is_some() {
                        "status"
                    } else {
                        "challenge"
                    },
                    waited_ms: (monotonic_ns() - start) / 1_000_000,
                });
            }
        }
    }
}
