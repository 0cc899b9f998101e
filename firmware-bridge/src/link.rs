//! One UDP socket for the bridge, made with `socket2`, with a peer
//! allow-list.
//!
//! The socket is shaped for control traffic, not throughput: DSCP EF
//! (Expedited Forwarding, IP TOS byte 0xB8) so switches that honour it
//! queue set-points ahead of bulk traffic; a small receive buffer so a
//! stalled reader finds a few recent datagrams rather than seconds of old
//! ones; non-blocking (the host's control loop never waits on the network).
//! A receiver that owns its loop waits with [`UdpLink::wait_readable`]
//! (`poll(2)` with a high-resolution timeout: `SO_RCVTIMEO` is rounded up
//! to the kernel's tick, 4 ms here, which would make a 1 ms loop a 4 ms one).
//!
//! Datagrams from addresses not on the allow-list are dropped and counted
//! before anything decodes them.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;
use std::vec::Vec;

use socket2::{Domain, Protocol, SockAddr, Socket, Type};

/// DSCP EF in the IP TOS byte (46 << 2).
pub const TOS_DSCP_EF: u32 = 0xB8;

/// What can go wrong with the socket.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// A socket call failed.
    #[error("UDP {op} {addr}: {source}")]
    Io {
        /// The call (`bind`, `send to`, ...).
        op: &'static str,
        /// The address involved.
        addr: SocketAddr,
        /// The OS error.
        source: io::Error,
    },
}

/// How to make the socket.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkConfig {
    /// Local address (port 0: an ephemeral port).
    pub bind: SocketAddr,
    /// Peers whose datagrams are read. An entry with port 0 allows every
    /// port of its IP address. Empty: nobody.
    pub allow: Vec<SocketAddr>,
    /// Receive buffer asked of the kernel, bytes (Linux doubles it and
    /// enforces a minimum of about 2 KiB).
    pub recv_buffer: usize,
}

impl LinkConfig {
    /// Bound to `bind`, reading only from `allow`, non-blocking, 4 KiB of
    /// receive buffer (about forty messages).
    pub fn new(bind: SocketAddr, allow: Vec<SocketAddr>) -> Self {
        LinkConfig {
            bind,
            allow,
            recv_buffer: 4096,
        }
    }
}

/// Counters of the socket.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Datagrams sent.
    pub sent: u64,
    /// Sends dropped because the socket's send buffer was full.
    pub send_dropped: u64,
    /// Datagrams read from allowed peers.
    pub received: u64,
    /// Datagrams from peers not on the allow-list (dropped unread).
    pub foreign: u64,
}

/// A configured UDP socket.
#[derive(Debug)]
pub struct UdpLink {
    socket: UdpSocket,
    local: SocketAddr,
    allow: Vec<SocketAddr>,
    counters: LinkCounters,
}

impl UdpLink {
    /// Makes and binds the socket.
    ///
    /// Errors: the OS refused a step (the address is in use, ...).
    pub fn bind(config: &LinkConfig) -> Result<Self, LinkError> {
        let addr = config.bind;
        let io = |op: &'static str| move |source| LinkError::Io { op, addr, source };
        let socket = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))
            .map_err(io("socket"))?;
        match addr {
            SocketAddr::V4(_) => socket.set_tos_v4(TOS_DSCP_EF).map_err(io("set TOS"))?,
            SocketAddr::V6(_) => socket
                .set_tclass_v6(TOS_DSCP_EF)
                .map_err(io("set traffic class"))?,
        }
        socket
            .set_recv_buffer_size(config.recv_buffer)
            .map_err(io("set receive buffer"))?;
        socket
            .set_nonblocking(true)
            .map_err(io("set non-blocking"))?;
        socket.bind(&SockAddr::from(addr)).map_err(io("bind"))?;
        let socket: UdpSocket = socket.into();
        let local = socket.local_addr().map_err(io("local address"))?;
        Ok(UdpLink {
            socket,
            local,
            allow: config.allow.clone(),
            counters: LinkCounters::default(),
        })
    }

    /// Foreign (or interrupted) reads [`UdpLink::recv`] makes at most
    /// before it returns `None`.
    pub const MAX_FOREIGN_PER_RECV: usize = 32;

    /// The bound address (with the port the OS chose).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The TOS byte the socket marks its datagrams with.
    pub fn tos(&self) -> io::Result<u32> {
        match self.local {
            SocketAddr::V4(_) => socket2::SockRef::from(&self.socket).tos_v4(),
            SocketAddr::V6(_) => socket2::SockRef::from(&self.socket).tclass_v6(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// Whether `peer` is on the allow-list.
    pub fn allowed(&self, peer: &SocketAddr) -> bool {
        self.allow
            .iter()
            .any(|a| a.ip() == peer.ip() && (a.port() == 0 || a.port() == peer.port()))
    }

    /// Sends one datagram. Returns `false` when the send buffer was full
    /// (the datagram is dropped, as the network might have dropped it).
    ///
    /// Errors: any other OS error.
    pub fn send_to(&mut self, bytes: &[u8], to: SocketAddr) -> Result<bool, LinkError> {
        match self.socket.send_to(bytes, to) {
            Ok(_) => {
                self.counters.sent += 1;
                Ok(true)
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                self.counters.send_dropped += 1;
                Ok(false)
            }
            Err(source) => Err(LinkError::Io {
                op: "send to",
                addr: to,
                source,
            }),
        }
    }

    /// Waits up to `timeout` for a datagram to read; whether one is there.
    pub fn wait_readable(&self, timeout: Duration) -> bool {
        use rustix::event::{PollFd, PollFlags, Timespec, poll};
        let ts = Timespec {
            tv_sec: timeout.as_secs() as _,
            tv_nsec: timeout.subsec_nanos() as _,
        };
        let mut fds = [PollFd::new(&self.socket, PollFlags::IN)];
        matches!(poll(&mut fds, Some(&ts)), Ok(n) if n > 0)
    }

    /// The next datagram from an allowed peer, or `None` if there is none
    /// now (the socket is non-blocking) or [`UdpLink::MAX_FOREIGN_PER_RECV`]
    /// datagrams from anyone else came first: those are dropped and counted
    /// on the way, and a flood of them cannot keep the caller here. A
    /// datagram longer than `buf` is truncated to it (so give one byte more
    /// than the longest message, and decode refuses it by its length).
    ///
    /// Errors: an OS error other than "nothing to read".
    pub fn recv(&mut self, buf: &mut [u8]) -> Result<Option<(usize, SocketAddr)>, LinkError> {
        for _ in 0..Self::MAX_FOREIGN_PER_RECV {
            match self.socket.recv_from(buf) {
                Ok((n, peer)) => {
                    if self.allowed(&peer) {
                        self.counters.received += 1;
                        return Ok(Some((n, peer)));
                    }
                    self.counters.foreign += 1;
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // An ICMP error for an earlier send (peer not listening):
                // not this read's business; the link state shows it.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                Err(source) => {
                    return Err(LinkError::Io {
                        op: "receive on",
                        addr: self.local,
                        source,
                    });
                }
            }
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_read_drops_a_bounded_number_of_foreign_datagrams_then_returns() {
        // Version 1 read foreign datagrams until the socket was empty: a
        // sender faster than that read kept the caller (and the receiver's
        // watchdog) in it for as long as it sent.
        let mut config = LinkConfig::new(
            "127.0.0.1:0".parse().unwrap(),
            std::vec!["127.0.0.1:1".parse().unwrap()],
        );
        config.recv_buffer = 1 << 20;
        let mut link = UdpLink::bind(&config).unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        for _ in 0..100 {
            stranger.send_to(&[0u8; 8], link.local_addr()).unwrap();
        }
        assert!(link.wait_readable(Duration::from_secs(1)));
        let mut buf = [0u8; 16];
        let mut reads = std::vec::Vec::new();
        loop {
            let got = link.recv(&mut buf).unwrap();
            assert_eq!(got, None);
            reads.push(link.counters().foreign);
            if !link.wait_readable(Duration::ZERO) {
                break;
            }
        }
        // Loopback delivers every datagram sent into a buffer this large.
        assert_eq!(reads, [32, 64, 96, 100]);
    }
}
