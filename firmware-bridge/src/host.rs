//! The host's end of the bridge: sends set-points, heartbeats and stops
//! to one receiver, follows its status, and reports the link's state.
//!
//! Nothing here blocks except [`BridgeHost::wait_for_status`] (the
//! connection handshake, with a timeout): sends and [`BridgeHost::poll`]
//! are non-blocking, and nothing allocates once the host is built.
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

use crate::accept::Acceptor;
use crate::clock::monotonic_ns;
use crate::link::{LinkConfig, LinkCounters, LinkError, UdpLink};
use crate::wire::{
    Body, EncodeError, Header, MAX_MESSAGE_LEN, Message, SetPoint, Status, StopReason,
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
    /// This host's session (default: from the clock and process id).
    pub session: u32,
    /// Status age beyond which the link is degraded.
    pub degraded_after: Duration,
    /// Status age beyond which the link is down.
    pub down_after: Duration,
    /// How many times a stop is sent (each with its own sequence number:
    /// UDP may drop any one of them).
    pub stop_repeats: u32,
}

impl HostConfig {
    /// Defaults for `peer`: degraded after 50 ms, down after 200 ms, stops
    /// sent three times.
    pub fn new(peer: SocketAddr) -> Self {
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
            session: crate::receiver::session_id(),
            degraded_after: Duration::from_millis(50),
            down_after: Duration::from_millis(200),
            stop_repeats: 3,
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
    /// The receiver did not answer the handshake.
    #[error("no status from {peer} within {waited_ms} ms")]
    NoAnswer {
        /// The receiver.
        peer: SocketAddr,
        /// How long the host waited.
        waited_ms: u64,
    },
}

/// The newest status and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusReading {
    /// Its header (receiver's session, sequence, clock).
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
    /// Datagrams from the peer that did not decode, or were not statuses.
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

/// The host's end of one bridge link.
#[derive(Debug)]
pub struct BridgeHost {
    config: HostConfig,
    link: UdpLink,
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
    /// Binds the host's socket (non-blocking, DSCP EF, allow-list).
    ///
    /// Errors: the socket cannot be made or bound.
    pub fn bind(config: HostConfig) -> Result<Self, HostError> {
        let link = UdpLink::bind(&LinkConfig::new(config.bind, config.allow.clone()))?;
        Ok(BridgeHost {
            config,
            link,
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
        let header = Header {
            session: self.config.session,
            sequence: self.sequence + 1,
            timestamp_ns: monotonic_ns(),
        };
        let n = Message::new(header, body).encode(&mut self.out)?;
        self.sequence += 1;
        self.link.send_to(&self.out[..n], self.config.peer)?;
        Ok(header)
    }

    /// Sends a set-point; returns its header.
    ///
    /// Errors: a non-finite value (nothing is sent); the socket failed.
    pub fn send_set_point(&mut self, set_point: SetPoint) -> Result<Header, HostError> {
        let header = self.send(Body::SetPoint(set_point))?;
        self.last_set_point = Some((header, set_point));
        Ok(header)
    }

    /// Sends a heartbeat.
    ///
    /// Errors: the socket failed.
    pub fn send_heartbeat(&mut self) -> Result<Header, HostError> {
        self.send(Body::Heartbeat)
    }

    /// Sends a stop [`HostConfig::stop_repeats`] times (at least once).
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

    /// Reads every datagram waiting (keeping the newest accepted status)
    /// and updates the link state.
    ///
    /// Errors: the socket failed (the state is still updated).
    pub fn poll(&mut self) -> Result<LinkState, HostError> {
        let mut result = Ok(());
        loop {
            match self.link.recv(&mut self.inbuf) {
                Ok(Some((n, _))) => {
                    let now = monotonic_ns();
                    match Message::decode(&self.inbuf[..n]) {
                        Ok(Message {
                            header,
                            body: Body::Status(status),
                        }) => match self.acceptor.accept(&header, now, false, false) {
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

    /// Sends heartbeats every `interval` until a status arrives or
    /// `timeout` passes (blocking: the connection handshake).
    ///
    /// Errors: no answer in time; the socket failed.
    pub fn wait_for_status(
        &mut self,
        timeout: Duration,
        interval: Duration,
    ) -> Result<StatusReading, HostError> {
        let start = monotonic_ns();
        let end = start + timeout.as_nanos() as u64;
        let before = self.counters.statuses;
        loop {
            self.send_heartbeat()?;
            let next = monotonic_ns() + interval.as_nanos() as u64;
            while monotonic_ns() < next.min(end) {
                self.poll()?;
                if self.counters.statuses > before {
                    if let Some(r) = self.latest {
                        return Ok(r);
                    }
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            if monotonic_ns() >= end {
                return Err(HostError::NoAnswer {
                    peer: self.config.peer,
                    waited_ms: (monotonic_ns() - start) / 1_000_000,
                });
            }
        }
    }
}
