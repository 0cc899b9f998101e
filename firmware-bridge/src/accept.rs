//! Which decoded messages a receiver may act on: the session, sequence and
//! age rules, without I/O or allocation (firmware runs the same code).
//!
//! - **Sequence.** Within a session every accepted message has a sequence
//!   number greater than the last accepted one: duplicates and packets
//!   overtaken by newer ones are refused.
//! - **Session.** The first message sets the session. A message of another
//!   session is refused while the receiver is moving; when it is not, the
//!   new session takes over (a restarted host starts again from 1).
//! - **Age.** The sender's clock is not the receiver's, so the age of a
//!   message is estimated: `offset = arrival − timestamp` (receiver clock
//!   minus sender clock) is smallest for the fastest packet; the estimated
//!   age of a packet is its offset less the smallest offset seen in the
//!   session. The smallest offset creeps up by [`Acceptor::DRIFT_PPM`] of
//!   elapsed time so clock drift between the two ends is not mistaken for
//!   delay. The first packet of a session has age 0 by definition: age
//!   protects against packets held up in a queue, not against a stale
//!   first packet (the session rule and the host's fresh start cover that).

use crate::wire::Header;

/// Why an otherwise valid message is not acted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Reject {
    /// Sequence not greater than the last accepted (duplicate, or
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
    /// From another session while the receiver is moving.
    #[error("session {got} while session {current} is moving the robot")]
    Session {
        /// The message's session.
        got: u32,
        /// The running session.
        current: u32,
    },
}

/// Session, sequence and age state for one direction of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Acceptor {
    max_age_ns: u64,
    session: Option<u32>,
    last_sequence: u64,
    /// Smallest (arrival − timestamp) seen, ns, and when it was last moved.
    min_offset: Option<(i64, u64)>,
}

impl Acceptor {
    /// How fast the smallest offset creeps up, parts per million of
    /// elapsed time: tolerates this much drift between the two clocks.
    pub const DRIFT_PPM: u64 = 200;

    /// An acceptor that refuses messages older than `max_age_ns`.
    pub const fn new(max_age_ns: u64) -> Self {
        Acceptor {
            max_age_ns,
            session: None,
            last_sequence: 0,
            min_offset: None,
        }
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

    /// Decides on `header`, arrived at `arrival_ns` (receiver clock). `moving`:
    /// whether the receiver is following a session now (another session may
    /// not take over). `check_age`: apply the age rule (set-points and
    /// heartbeats; a stop is obeyed however late).
    ///
    /// On acceptance the state moves on and the estimated age is returned.
    pub fn accept(
        &mut self,
        header: &Header,
        arrival_ns: u64,
        moving: bool,
        check_age: bool,
    ) -> Result<u64, Reject> {
        let mut next = *self;
        match self.session {
            Some(s) if s == header.session => {}
            Some(s) if moving => {
                return Err(Reject::Session {
                    got: header.session,
                    current: s,
                });
            }
            _ => {
                next.session = Some(header.session);
                next.last_sequence = 0;
                next.min_offset = None;
            }
        }
        if header.sequence <= next.last_sequence {
            return Err(Reject::Sequence {
                got: header.sequence,
                last: next.last_sequence,
            });
        }
        let offset = arrival_ns.wrapping_sub(header.timestamp_ns) as i64;
        let (min, since) = match next.min_offset {
            None => (offset, arrival_ns),
            Some((min, since)) => {
                let crept = arrival_ns.saturating_sub(since) / 1_000_000 * Self::DRIFT_PPM;
                let crept = min.saturating_add(i64::try_from(crept).unwrap_or(i64::MAX));
                if offset <= crept {
                    (offset, arrival_ns)
                } else {
                    (crept, arrival_ns)
                }
            }
        };
        let age = offset.saturating_sub(min).max(0) as u64;
        if check_age && age > self.max_age_ns {
            return Err(Reject::TooOld {
                age_ns: age,
                max_ns: self.max_age_ns,
            });
        }
        next.min_offset = Some((min, since));
        next.last_sequence = header.sequence;
        *self = next;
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

    #[test]
    fn duplicates_and_reordered_packets_are_refused() {
        let mut a = Acceptor::new(20_000_000);
        // Sender clock 5 s ahead of the receiver's: only differences matter.
        let skew = 5_000_000_000u64;
        assert_eq!(a.accept(&h(1, 1, skew + 1000), 1100, false, true), Ok(0));
        assert_eq!(a.accept(&h(1, 3, skew + 3000), 3100, true, true), Ok(0));
        assert_eq!(
            a.accept(&h(1, 3, skew + 3000), 3200, true, true),
            Err(Reject::Sequence { got: 3, last: 3 })
        );
        assert_eq!(
            a.accept(&h(1, 2, skew + 2000), 3300, true, true),
            Err(Reject::Sequence { got: 2, last: 3 })
        );
        assert_eq!(a.last_sequence(), 3);
    }

    #[test]
    fn a_packet_held_up_longer_than_the_max_age_is_refused() {
        let mut a = Acceptor::new(20_000_000);
        a.accept(&h(1, 1, 0), 100_000, false, true).unwrap();
        // Sent 10 ms later, arrives 30 ms after that: 30 ms less the
        // drift allowance over the 40 ms since the first (8 us).
        assert_eq!(
            a.accept(&h(1, 2, 10_000_000), 40_100_000, true, true),
            Err(Reject::TooOld {
                age_ns: 30_000_000 - 40 * Acceptor::DRIFT_PPM,
                max_ns: 20_000_000
            })
        );
        // Refused packets do not move the state: 3 is still fine.
        assert_eq!(
            a.accept(&h(1, 3, 41_000_000), 41_100_000, true, true),
            Ok(0)
        );
        // A stop is obeyed however late.
        assert!(
            a.accept(&h(1, 4, 42_000_000), 99_000_000, true, false)
                .is_ok()
        );
    }

    #[test]
    fn another_session_takes_over_only_when_not_moving() {
        let mut a = Acceptor::new(20_000_000);
        a.accept(&h(1, 10, 0), 0, false, true).unwrap();
        assert_eq!(
            a.accept(&h(2, 1, 0), 1000, true, true),
            Err(Reject::Session { got: 2, current: 1 })
        );
        assert_eq!(a.accept(&h(2, 1, 5000), 6000, false, true), Ok(0));
        assert_eq!(a.session(), Some(2));
        assert_eq!(a.last_sequence(), 1);
    }

    #[test]
    fn drift_within_the_allowance_is_not_age() {
        let mut a = Acceptor::new(1_000_000);
        // The sender's clock runs 100 ppm slow: over 100 s the offset grows
        // by 10 ms, ten times the max age, yet nothing is refused.
        let mut t = 0u64;
        for k in 1..=1000u64 {
            t += 100_000_000;
            let sent = t - t / 10_000;
            assert!(
                a.accept(&h(1, k, sent), t + 50_000, true, true).is_ok(),
                "{k}"
            );
        }
    }
}
