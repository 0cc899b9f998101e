//! Latency records per stage: preallocated, percentiles on demand.

use serde::Serialize;

/// Median and tail of a set of latencies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Median, microseconds.
    pub p50_us: f64,
    /// 99th percentile (nearest rank), microseconds.
    pub p99_us: f64,
    /// Samples.
    pub n: usize,
}

impl Stats {
    /// Statistics of `samples_us` (sorted in place). All zero when empty.
    pub fn from_samples(samples_us: &mut [f64]) -> Stats {
        if samples_us.is_empty() {
            return Stats {
                p50_us: 0.0,
                p99_us: 0.0,
                n: 0,
            };
        }
        samples_us.sort_by(f64::total_cmp);
        let n = samples_us.len();
        let p50 = if n % 2 == 1 {
            samples_us[n / 2]
        } else {
            (samples_us[n / 2 - 1] + samples_us[n / 2]) / 2.0
        };
        let p99 = samples_us[((0.99 * (n - 1) as f64).round() as usize).min(n - 1)];
        Stats {
            p50_us: p50,
            p99_us: p99,
            n,
        }
    }
}

/// Samples of one stage in a ring of fixed capacity (the newest kept).
#[derive(Debug, Clone)]
pub struct LatencyRecord {
    samples_us: Vec<f64>,
    next: usize,
    total: u64,
}

impl LatencyRecord {
    /// A record keeping the last `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        LatencyRecord {
            samples_us: Vec::with_capacity(capacity.max(1)),
            next: 0,
            total: 0,
        }
    }

    /// Adds one sample, microseconds. Never allocates.
    pub fn record(&mut self, us: f64) {
        if self.samples_us.len() < self.samples_us.capacity() {
            self.samples_us.push(us);
        } else {
            self.samples_us[self.next] = us;
            self.next = (self.next + 1) % self.samples_us.len();
        }
        self.total += 1;
    }

    /// Samples recorded in all.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Median and p99 of the kept samples (allocates a copy).
    pub fn stats(&self) -> Stats {
        let mut copy = self.samples_us.clone();
        Stats::from_samples(&mut copy)
    }
}

/// The controller's per-stage latencies.
#[derive(Debug, Clone)]
pub struct Telemetry {
    /// Perception (both sensors, to the tensor).
    pub perception: LatencyRecord,
    /// Policy inference.
    pub policy: LatencyRecord,
    /// Shaping, frame mapping and sending the command.
    pub command: LatencyRecord,
}

impl Telemetry {
    /// Records keeping `capacity` samples each.
    pub fn new(capacity: usize) -> Self {
        Telemetry {
            perception: LatencyRecord::new(capacity),
            policy: LatencyRecord::new(capacity),
            command: LatencyRecord::new(capacity),
        }
    }

    /// The three stages' statistics.
    pub fn report(&self) -> TelemetryReport {
        TelemetryReport {
            perception: self.perception.stats(),
            policy: self.policy.stats(),
            command: self.command.stats(),
        }
    }
}

/// Statistics of every stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TelemetryReport {
    /// Perception.
    pub perception: Stats,
    /// Policy.
    pub policy: Stats,
    /// Command step.
    pub command: Stats,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_match_hand_computed_values() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = Stats::from_samples(&mut v);
        assert_eq!(s.p50_us, 50.5);
        assert_eq!(s.p99_us, 99.0);
        assert_eq!(s.n, 100);
        let s = Stats::from_samples(&mut [3.0, 1.0, 2.0]);
        assert_eq!((s.p50_us, s.p99_us), (2.0, 3.0));
        assert_eq!(Stats::from_samples(&mut []).n, 0);
    }
}
