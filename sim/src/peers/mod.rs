//! Simulated industrial robot controllers: each plays a vendor's
//! controller at its real cycle, with its real reaction to a late, missing
//! or malformed answer, and moves a simulated robot by what it receives.
//! The tests run the SDK's adapters (and the vendors' own client
//! libraries, from Python) against them; `tactile peer` runs one by hand.
//!
//! Each module has its own configuration and faults; what they share is
//! the pace ([`Pacer`]) and the report ([`PeerReport`]).

pub mod egm;
pub mod fanuc;
pub mod rsi;
pub mod rtde;

use std::time::{Duration, Instant};

/// What a simulated controller did, so far or in all.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct PeerReport {
    /// Cycles the controller sent (status packets, `<Rob>` messages...).
    pub cycles: u64,
    /// Answers it accepted.
    pub answered: u64,
    /// Answers that came late or not at all, by its own count.
    pub late: u64,
    /// Packets it refused (malformed, wrong sequence, wrong sender).
    pub refused: u64,
    /// Cycles its own thread woke up too late to send ([`Pacer::overruns`]:
    /// the host descheduled it for more than a cycle). A real controller
    /// never misses one; the simulated one skips them on its clock, as an
    /// interpolator does, so tests read their bounds from this count
    /// rather than expect every cycle sent.
    pub overruns: u64,
    /// The robot's tool-centre position, base frame, m.
    pub position: [f64; 3],
    /// Why the controller stopped the robot, in the vendor's words (its
    /// error message or status), once it has.
    pub stopped: Option<String>,
    /// Per answered cycle (the first `record` only): from the controller
    /// sending its cycle to the answer's arrival, ns.
    pub latency_ns: Vec<u64>,
}

/// Median, 99th percentile and maximum of latencies, ns (zeros when empty).
pub fn latency_summary(latency_ns: &[u64]) -> (u64, u64, u64) {
    if latency_ns.is_empty() {
        return (0, 0, 0);
    }
    let mut sorted = latency_ns.to_vec();
    sorted.sort_unstable();
    let at = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
    (at(0.5), at(0.99), sorted[sorted.len() - 1])
}

/// A controller's cycle on absolute deadlines: a late wake-up does not
/// shift the cycles after it, and a cycle missed entirely is counted and
/// skipped, as a real-time controller's interpolator does.
#[derive(Debug)]
pub struct Pacer {
    cycle: Duration,
    next: Instant,
    /// Deadlines missed by more than a cycle (skipped).
    pub overruns: u64,
}

impl Pacer {
    /// The first deadline is one cycle from now.
    pub fn new(cycle: Duration) -> Self {
        Pacer {
            cycle,
            next: Instant::now() + cycle,
            overruns: 0,
        }
    }

    /// The cycle.
    pub fn cycle(&self) -> Duration {
        self.cycle
    }

    /// The next deadline.
    pub fn deadline(&self) -> Instant {
        self.next
    }

    /// Sleeps until the next deadline and moves it on by one cycle
    /// (skipping the ones already missed by more than a cycle).
    pub fn wait(&mut self) {
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        }
        self.next += self.cycle;
        let now = Instant::now();
        while self.next + self.cycle < now {
            self.next += self.cycle;
            self.overruns += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_summary_is_rank_based() {
        let v: Vec<u64> = (1..=100).rev().collect();
        assert_eq!(latency_summary(&v), (51, 99, 100));
        assert_eq!(latency_summary(&[]), (0, 0, 0));
    }

    #[test]
    fn pacer_keeps_absolute_deadlines() {
        let mut p = Pacer::new(Duration::from_millis(2));
        let first = p.deadline();
        // A late start: the next deadlines stay on the grid.
        std::thread::sleep(Duration::from_millis(9));
        p.wait();
        let d = p.deadline() - first;
        assert_eq!(d.as_nanos() % Duration::from_millis(2).as_nanos(), 0);
        assert!(
            p.overruns >= 2,
            "{} overruns after 9 ms on a 2 ms grid",
            p.overruns
        );
        assert!(p.deadline() > Instant::now() - Duration::from_millis(2));
    }
}
