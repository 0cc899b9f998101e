//! Latency records per stage: preallocated, percentiles on demand.

use serde::Serialize;

use crate::bench::Stats;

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
