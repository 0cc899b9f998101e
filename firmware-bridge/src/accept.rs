//! Which authenticated messages a receiver may act on: the session,
//! sequence and age rules, without I/O or allocation (firmware runs the
//! same code). Only messages whose tag verified come here: nothing
//! unauthenticated moves this state.
//!
//! - **Session.** [`Acceptor::begin`] starts a session (the handshake
//!   completed); a message of any other session is refused.
//! - **Sequence.** Within a session every accepted message has a sequence
//!   number greater than the last accepted one: duplicates, replays and
//!   packets overtaken by newer ones are refused.
//! - **Age.** The sender's clock is not the receiver's, so the age of a
//!   message is estimated: `offset = arrival − timestamp` (receiver clock
//!   minus sender clock) is smallest for the fastest packet; the estimated
//!   age of a packet is its offset less the smallest offset seen in the
//!   session. The smallest offset creeps up by [`Acceptor::DRIFT_PPM`] of
//!   the time since it was seen, so that clock drift between the two ends
//!   is not mistaken for delay. The first packet of a session has age 0 by
//!   definition: it comes right after the handshake's round trip.

use crate::wire::Header;

/// Why an authenticated message is not acted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Reject {
    /// Sequence not greater than the last accepted (duplicate, replay, or
    /// overtaken by a newer packet).
    #[error("sequence {got} is not after {last}")]
    Sequence {
        /// The message's sequence.
        got: u64,
        /// The last accepted.
        last: u64,
    },
    /// Held up in transit for longer than the maximum age.
    #[error("{age_ns} ns old (at most {max_ns} ns)")]
    TooOld {
        /// Estimated age.
        age_ns: u64,
        /// The limit.
        max_ns: u64,
    },
    /// Not of the session being followed (or no session yet).
    #[error("session {got:#x}, following {current:?}")]
    Session {
        /// The message's session.
        got: u32,
        /// The session being followed.
        current: Option<u32>,
    },
}

/// Session, sequence and age state for one direction of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Acceptor {
    max_age_ns: u64,
    session: Option<u32>,
    last_sequence: u64,
    /// Smallest (arrival − timestamp) seen, ns, and when it was seen.
    min_offset: Option<(i64, u64)>,
}

impl Acceptor {
    /// How fast the smallest offset creeps up, parts per million of
    /// elapsed time: tolerates this much drift between the two clocks.
    pub const DRIFT_PPM: u64 = 200;

    /// An acceptor that refuses messages older than `max_age_ns`, following
    /// no session yet.
    pub const fn new(max_age_ns: u64) -> Self {
        Acceptor {
            max_age_ns,
            session: None,
            last_sequence: 0,
            min_offset: None,
        }
    }

    /// Follows `session` from now on, sequence and clock offset afresh.
    pub fn begin(&mut self, session: u32) {
        *self = Acceptor::new(self.max_age_ns);
        self.session = Some(session);
    }

    /// The session being followed.
    pub const fn session(&self) -> Option<u32> {
        self.session
    }

    /// The last accepted sequence number (0: none).
    pub const fn last_sequence(&self) -> u64 {
        self.last_sequence
    }

    /// The maximum age, ns.
    pub const fn max_age_ns(&self) -> u64 {
        self.max_age_ns
    }

    /// The smallest offset a message arriving at `arrival_ns` is measured
    /// against: the smallest seen, crept up by the drift allowance over the
    /// time since it was seen (exact at any message rate: the creep is
    /// computed from when the minimum was seen, never accumulated in
    /// truncated steps).
    fn floor(&self, arrival_ns: u64) -> Option<i64> {
        self.min_offset.map(|(min, since)| {
            let elapsed = u128::from(arrival_ns.saturating_sub(since));
            let crept = elapsed * u128::from(Self::DRIFT_PPM) / 1_000_000;
            min.saturating_add(i64::try_from(crept).unwrap_or(i64::MAX))
        })
    }

    /// Decides on `header`, arrived at `arrival_ns` (receiver clock).
    /// `check_age`: apply the age rule (set-points and heartbeats; a stop is
    /// obeyed however late).
    ///
    /// On acceptance the state moves on and the estimated age is returned;
    /// on refusal nothing changes.
    pub fn accept(
        &mut self,
        header: &Header,
        arrival_ns: u64,
        check_age: bool,
    ) -> Result<u64, Reject> {
        if self.session != Some(header.session) {
            return Err(Reject::Session {
                got: header.session,
                current: self.session,
            });
        }
        if header.sequence <= self.last_sequence {
            return Err(Reject::Sequence {
                got: header.sequence,
                last: self.last_sequence,
            });
        }
        let offset = arrival_ns.wrapping_sub(header.timestamp_ns) as i64;
        let (age, min) = match self.floor(arrival_ns) {
            Some(floor) if offset > floor => (offset.saturating_sub(floor) as u64, None),
            // A new fastest packet: age 0, and the floor starts again here.
            _ => (0, Some((offset, arrival_ns))),
        };
        if check_age && age > self.max_age_ns {
            return Err(Reject::TooOld {
                age_ns: age,
                max_ns: self.max_age_ns,
            });
        }
        if min.is_some() {
            self.min_offset = min;
        }
        self.last_sequence = header.sequence;
        Ok(age)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(session: u32, sequence: u64, timestamp_ns: u64) -> Header {
        Header {
            session,
            sequence,
            timestamp_ns,
        }
    }

    fn following(session: u32, max_age_ns: u64) -> Acceptor {
        let mut a = Acceptor::new(max_age_ns);
        a.begin(session);
        a
    }

    #[test]
    fn duplicates_and_reordered_packets_are_refused() {
        let mut a = following(1, 20_000_000);
        // Sender clock 5 s ahead of the receiver's: only differences matter.
        let skew = 5_000_000_000u64;
        assert_eq!(a.accept(&h(1, 1, skew + 1000), 1100, true), Ok(0));
        assert_eq!(a.accept(&h(1, 3, skew + 3000), 3100, true), Ok(0));
        assert_eq!(
            a.accept(&h(1, 3, skew + 3000), 3200, true),
            Err(Reject::Sequence { got: 3, last: 3 })
        );
        assert_eq!(
            a.accept(&h(1, 2, skew + 2000), 3300, true),
            Err(Reject::Sequence { got: 2, last: 3 })
        );
        assert_eq!(a.last_sequence(), 3);
    }

    #[test]
    fn a_packet_held_up_longer_than_the_max_age_is_refused() {
        let mut a = following(1, 20_000_000);
        a.accept(&h(1, 1, 0), 100_000, true).unwrap();
        // Sent 10 ms later, arrives 30 ms after that: 30 ms less the
        // drift allowance over the 40 ms since the first (8 us).
        assert_eq!(
            a.accept(&h(1, 2, 10_000_000), 40_100_000, true),
            Err(Reject::TooOld {
                age_ns: 30_000_000 - 40 * Acceptor::DRIFT_PPM,
                max_ns: 20_000_000
            })
        );
        // Refused packets do not move the state: 3 is still fine.
        assert_eq!(a.accept(&h(1, 3, 41_000_000), 41_100_000, true), Ok(0));
        // A stop is obeyed however late.
        assert!(a.accept(&h(1, 4, 42_000_000), 99_000_000, false).is_ok());
    }

    #[test]
    fn only_the_session_begun_is_followed() {
        let mut a = Acceptor::new(20_000_000);
        assert_eq!(
            a.accept(&h(1, 1, 0), 0, true),
            Err(Reject::Session {
                got: 1,
                current: None
            })
        );
        a.begin(1);
        a.accept(&h(1, 10, 0), 0, true).unwrap();
        assert_eq!(
            a.accept(&h(2, 11, 0), 1000, true),
            Err(Reject::Session {
                got: 2,
                current: Some(1)
            })
        );
        // A new session starts from sequence 1 with a fresh clock offset.
        a.begin(2);
        assert_eq!(a.accept(&h(2, 1, 9_000_000_000), 6000, true), Ok(0));
        assert_eq!(a.session(), Some(2));
        assert_eq!(a.last_sequence(), 1);
    }

    /// The sender's clock runs 100 ppm slow: over 100 s the offset grows by
    /// 10 ms, ten times the max age, yet nothing is refused, at any rate.
    fn drift_at(period_ns: u64) {
        let mut a = following(1, 1_000_000);
        let mut t = 0u64;
        let ticks = 100_000_000_000 / period_ns;
        for k in 1..=ticks {
            t += period_ns;
            let sent = t - t / 10_000;
            assert!(
                a.accept(&h(1, k, sent), t + 50_000, true).is_ok(),
                "{k} of {ticks} at a {period_ns} ns period"
            );
        }
    }

    #[test]
    fn drift_within_the_allowance_is_not_age_at_10_hz() {
        drift_at(100_000_000);
    }

    #[test]
    fn drift_within_the_allowance_is_not_age_at_1_khz_and_above() {
        // Version 1 crept the floor by whole milliseconds of each gap:
        // below 1 ms apart, nothing crept and drift became age.
        drift_at(1_000_000);
        drift_at(250_000);
    }

    #[test]
    fn the_allowance_is_exact_however_often_packets_come() {
        let mut a = following(1, u64::MAX);
        a.accept(&h(1, 1, 1_000_000), 1_001_000, true).unwrap();
        // 2000 packets 0.25 ms apart, each 1 ms slower than the first: the
        // last is measured against a floor crept by 200 ppm of the 0.5 s
        // since the first, 100 us (each gap alone creeps 50 ns, which
        // version 1 truncated to nothing).
        let mut age = 0;
        for k in 1..=2000u64 {
            let t = 1_001_000 + k * 250_000;
            age = a
                .accept(&h(1, 1 + k, t - 1_000 - 1_000_000), t, true)
                .unwrap();
        }
        assert_eq!(age, 1_000_000 - 100_000);
    }
}
