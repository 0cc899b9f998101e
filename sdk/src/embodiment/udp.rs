//! A robot behind the firmware bridge: set-points streamed over UDP to
//! custom controller firmware or a vendor-controller adapter
//! ([`tactile_firmware_bridge`], re-exported as [`bridge`]).
//!
//! The robot's own description (workspace, command kind and rate, limits,
//! tool orientation) is configuration: the wire carries set-points and
//! status only: [`UdpConfig::for_robot`] takes it from a
//! [`RobotDescription`].
//!
//! - [`UdpEmbodiment::connect`] blocks (up to [`UdpConfig::connect_timeout`])
//!   for the handshake under the robot's pre-shared key
//!   ([`bridge::wire::Psk`], from a key file with [`bridge::keyfile::read`]),
//!   and checks that the tool is inside the workspace. Nothing else blocks: [`Embodiment::command`] reads any
//!   waiting status and sends one datagram, without allocating.
//! - [`Embodiment::state`] is the newest status the receiver sent.
//! - [`Embodiment::stop`] sends an explicit stop several times (UDP may
//!   drop any one) and waits for the answer at most a quarter period (2 ms
//!   at most), so the state read next is where the robot stopped. The receiver's own watchdog stops the robot if the
//!   host falls silent.
//! - Errors: [`Error::Link`] ([`crate::ErrorKind::Io`]) when the socket
//!   fails or the receiver stops answering: the host has been sending for
//!   longer than [`bridge::host::HostConfig::down_after`] without a status
//!   back. (A host that holds still and sends nothing is not told off for
//!   the silence that follows: the link then reads down, but the next
//!   command is answered.) The controller stops the robot and reports it. A wrong command kind is
//!   [`Error::InvalidArgument`], a non-finite one [`Error::NonFinite`].

use std::net::SocketAddr;
use std::time::Duration;

use nalgebra::{Rotation3, Vector3};

pub use tactile_firmware_bridge as bridge;
use tactile_firmware_bridge::clock::monotonic_ns;
use tactile_firmware_bridge::host::{
    BridgeHost, HostConfig, HostCounters, HostError, LinkState, Transition,
};
use tactile_firmware_bridge::wire::{
    Header, Psk, ReceiverState, SetPoint, SetPointKind, StopReason,
};

use super::{
    Capabilities, Command, CommandKind, Embodiment, EmbodimentState, RobotDescription, WorkspaceBox,
};
use crate::error::{Error, Result};

/// How to reach and describe a robot behind the bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct UdpConfig {
    /// Its name (`panda`, ...).
    pub name: String,
    /// The socket side: receiver address, allow-list, link thresholds.
    pub host: HostConfig,
    /// Where the tool may go, base frame.
    pub workspace: WorkspaceBox,
    /// Command kind, rate and limits.
    pub capabilities: Capabilities,
    /// Tool orientation in the base frame (held).
    pub tool_to_base: Rotation3<f64>,
    /// How long [`UdpEmbodiment::connect`] waits for the first status.
    pub connect_timeout: Duration,
}

impl UdpConfig {
    /// `robot` at `peer`, which holds `key` (its workspace, kind, rate,
    /// limits and tool orientation).
    pub fn for_robot(peer: SocketAddr, key: Psk, robot: &RobotDescription) -> Self {
        UdpConfig {
            name: robot.name.clone(),
            host: HostConfig::new(peer, key),
            workspace: robot.workspace,
            capabilities: robot.capabilities(),
            tool_to_base: robot.tool_to_base,
            connect_timeout: Duration::from_secs(2),
        }
    }
}

/// The link as the host sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkReport {
    /// Up, degraded or down.
    pub state: LinkState,
    /// The last change of state.
    pub last_transition: Option<Transition>,
    /// The receiver's motion state in its newest status.
    pub receiver: ReceiverState,
    /// The receiver's watchdog period.
    pub receiver_watchdog: Duration,
    /// Sequence of the last set-point the receiver applied.
    pub applied_sequence: u64,
    /// Messages the receiver refused.
    pub receiver_rejected: u32,
    /// The host's counters.
    pub counters: HostCounters,
}

/// A robot commanded over the firmware bridge.
#[derive(Debug)]
pub struct UdpEmbodiment {
    config: UdpConfig,
    host: BridgeHost,
    /// The first send not yet answered by a status, host clock, ns.
    unanswered_since: Option<u64>,
}

fn link_error(peer: SocketAddr, e: HostError) -> Error {
    Error::Link {
        embodiment: "udp",
        peer: peer.to_string(),
        reason: e.to_string(),
    }
}

impl UdpEmbodiment {
    /// Binds the host's socket and waits for the receiver's first status.
    ///
    /// Errors: the configuration is invalid ([`Error::InvalidArgument`]:
    /// workspace, limits, a command rate at which two periods do not fit
    /// in the receiver's watchdog); the socket cannot be bound or nobody answers
    /// ([`Error::Link`]); the tool is outside the workspace
    /// ([`Error::InvalidArgument`]).
    pub fn connect(config: UdpConfig) -> Result<Self> {
        config.workspace.validate()?;
        config
            .capabilities
            .limits
            .validate("udp embodiment limits")?;
        let rate = config.capabilities.rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(Error::invalid("command rate", format!("{rate} Hz")));
        }
        let peer = config.host.peer;
        let mut host = BridgeHost::bind(config.host.clone()).map_err(|e| link_error(peer, e))?;
        let first = host
            .connect(config.connect_timeout, Duration::from_millis(20))
            .map_err(|e| link_error(peer, e))?;
        let position = Vector3::from(first.status.position);
        if !config.workspace.contains(&position, 1e-9) {
            return Err(Error::invalid(
                "udp robot position",
                format!(
                    "the receiver at {peer} reports the tool at {:?}, outside the {} workspace {:?}",
                    first.status.position, config.name, config.workspace
                ),
            ));
        }
        let watchdog = Duration::from_micros(u64::from(first.status.watchdog_us));
        let period = Duration::from_secs_f64(1.0 / rate);
        // One late or lost set-point must not trip the watchdog.
        if 2 * period > watchdog {
            return Err(Error::invalid(
                "command rate",
                format!(
                    "{rate} Hz sends every {period:?}: two periods do not fit in the receiver's \
                     {watchdog:?} watchdog (raise the rate or the receiver's watchdog)"
                ),
            ));
        }
        Ok(UdpEmbodiment {
            config,
            host,
            unanswered_since: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &UdpConfig {
        &self.config
    }

    /// The bridge's host end (its socket, counters, newest status).
    pub fn host(&self) -> &BridgeHost {
        &self.host
    }

    /// The last set-point sent, with its header (sequence, timestamp).
    pub fn last_sent(&self) -> Option<(Header, SetPoint)> {
        self.host.last_set_point()
    }

    /// Reads waiting statuses; the link as it is now.
    pub fn link(&mut self) -> LinkReport {
        // A socket error shows as the link going down.
        let _ = self.host.poll();
        let latest = self.host.latest().map(|r| r.status);
        LinkReport {
            state: self.host.link_state(),
            last_transition: self.host.last_transition(),
            receiver: latest.map_or(ReceiverState::Idle, |s| s.state),
            receiver_watchdog: Duration::from_micros(
                latest.map_or(0, |s| u64::from(s.watchdog_us)),
            ),
            applied_sequence: latest.map_or(0, |s| s.applied_sequence),
            receiver_rejected: latest.map_or(0, |s| s.rejected),
            counters: self.host.counters(),
        }
    }

    /// Sends a heartbeat (for hosts that idle between commands).
    ///
    /// Errors: the socket failed ([`Error::Link`]).
    pub fn heartbeat(&mut self) -> Result<()> {
        let peer = self.config.host.peer;
        self.host
            .send_heartbeat()
            .map_err(|e| link_error(peer, e))?;
        self.sent();
        Ok(())
    }

    /// Reads waiting statuses; fails if the host has been sending without
    /// an answer for longer than the down threshold.
    fn poll_answering(&mut self) -> Result<()> {
        let peer = self.config.host.peer;
        self.host.poll().map_err(|e| link_error(peer, e))?;
        let last_status = self.host.latest().map_or(0, |r| r.received_ns);
        match self.unanswered_since {
            Some(t) if last_status >= t => self.unanswered_since = None,
            Some(t) => {
                let waited = monotonic_ns().saturating_sub(t);
                if waited > self.config.host.down_after.as_nanos() as u64 {
                    return Err(Error::Link {
                        embodiment: "udp",
                        peer: peer.to_string(),
                        reason: format!(
                            "link down: no status for {:.0} ms of sending",
                            waited as f64 * 1e-6
                        ),
                    });
                }
            }
            None => {}
        }
        Ok(())
    }

    fn sent(&mut self) {
        if self.unanswered_since.is_none() {
            self.unanswered_since = Some(monotonic_ns());
        }
    }
}

impl Embodiment for UdpEmbodiment {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn workspace(&self) -> WorkspaceBox {
        self.config.workspace
    }

    fn capabilities(&self) -> Capabilities {
        self.config.capabilities
    }

    fn state(&mut self) -> Result<EmbodimentState> {
        self.poll_answering()?;
        // connect() saw a status, so there is one.
        let r = self
            .host
            .latest()
            .ok_or(Error::Internal("no status after connect"))?;
        Ok(EmbodimentState {
            position: Vector3::from(r.status.position),
            velocity: Vector3::from(r.status.velocity),
            tool_to_base: self.config.tool_to_base,
            time_ns: r.header.timestamp_ns,
        })
    }

    fn command(&mut self, command: &Command) -> Result<()> {
        let (kind, v) = match command {
            Command::Velocity(v) => (SetPointKind::Velocity, v),
            Command::DeltaPose(d) => (SetPointKind::DeltaPose, d),
        };
        let wanted = match self.config.capabilities.kind {
            CommandKind::Velocity => SetPointKind::Velocity,
            CommandKind::DeltaPose => SetPointKind::DeltaPose,
        };
        if kind != wanted {
            return Err(Error::invalid(
                "command",
                format!(
                    "{command:?} for {}, which takes {:?} commands",
                    self.config.name, self.config.capabilities.kind
                ),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                what: "embodiment command",
            });
        }
        self.poll_answering()?;
        let peer = self.config.host.peer;
        self.host
            .send_set_point(SetPoint {
                kind,
                value: [v.x, v.y, v.z],
            })
            .map_err(|e| link_error(peer, e))?;
        self.sent();
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        let peer = self.config.host.peer;
        let before = self.host.counters().statuses;
        let sent = self
            .host
            .send_stop(StopReason::Requested)
            .map_err(|e| link_error(peer, e));
        // Wait briefly for the answer, so that the state read next (the
        // controller holds the robot where it stopped) is the stopped one.
        // Bounded: a quarter period, at most 2 ms.
        let wait = Duration::from_secs_f64(0.25 / self.config.capabilities.rate_hz)
            .min(Duration::from_millis(2));
        let end = monotonic_ns() + wait.as_nanos() as u64;
        while sent.is_ok() && monotonic_ns() < end {
            let _ = self.host.poll();
            if self.host.counters().statuses > before {
                break;
            }
            std::thread::sleep(Duration::from_micros(50));
        }
        sent
    }
}
