//! The flight recorder: the last seconds of command steps, kept without
//! allocating, and frozen when a fault stops the robot.
//!
//! What an integrator needs to understand a stop (as libfranka's
//! `ControlException` log): when each step ran and how long after the one
//! before, which policy answer it used and how old its frames were, what
//! was commanded, where the robot said it was, and why it held.

use nalgebra::Vector3;

use super::shaping::Hold;

/// What a step sent to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sent {
    /// Nothing (held stopped).
    Nothing,
    /// A velocity command.
    Velocity,
    /// A set-point displacement.
    DeltaPose,
    /// A stop.
    Stop,
}

/// One command step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FlightRecord {
    /// The step's time, the host's clock, ns.
    pub now_ns: u64,
    /// The interval the step integrated over, s (the measured interval
    /// since the step before, or the nominal period on a fresh start).
    pub interval_s: f64,
    /// Sequence number of the policy answer used; 0: none yet.
    pub answer_seq: u64,
    /// Capture time of that answer's frames, ns (0 without one).
    pub capture_ns: u64,
    /// The policy's tool-frame velocity, m/s; `None`: no answer, or it failed.
    pub policy_tool: Option<[f64; 3]>,
    /// The commanded velocity, base frame, m/s.
    pub velocity: [f64; 3],
    /// What was sent.
    pub sent: Sent,
    /// Its value: the velocity (m/s) or the displacement (m).
    pub value: [f64; 3],
    /// The commanded position after the step, base frame, m.
    pub commanded_position: [f64; 3],
    /// Where the robot reported it was at the step, base frame, m.
    pub reported_position: [f64; 3],
    /// Why the velocity was held at zero, if it was.
    pub hold: Hold,
    /// How long the step took, µs.
    pub step_us: f64,
}

impl FlightRecord {
    /// A record with nothing in it (the preallocated slots).
    pub const EMPTY: FlightRecord = FlightRecord {
        now_ns: 0,
        interval_s: 0.0,
        answer_seq: 0,
        capture_ns: 0,
        policy_tool: None,
        velocity: [0.0; 3],
        sent: Sent::Nothing,
        value: [0.0; 3],
        commanded_position: [0.0; 3],
        reported_position: [0.0; 3],
        hold: Hold::None,
        step_us: 0.0,
    };

    pub(crate) fn with_velocity(mut self, v: &Vector3<f64>) -> Self {
        self.velocity = (*v).into();
        self
    }
}

/// A ring of the newest records, fixed capacity.
#[derive(Debug, Clone)]
pub struct FlightLog {
    records: Vec<FlightRecord>,
    /// Slot the next record goes to.
    next: usize,
    len: usize,
}

impl FlightLog {
    /// A log keeping the last `capacity` records (at least one).
    pub fn new(capacity: usize) -> Self {
        FlightLog {
            records: vec![FlightRecord::EMPTY; capacity.max(1)],
            next: 0,
            len: 0,
        }
    }

    /// Slots, fixed.
    pub fn capacity(&self) -> usize {
        self.records.len()
    }

    /// Records held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds one record, dropping the oldest when full. Never allocates.
    pub fn push(&mut self, record: FlightRecord) {
        let cap = self.records.len();
        self.records[self.next] = record;
        self.next = (self.next + 1) % cap;
        self.len = (self.len + 1).min(cap);
    }

    /// The records, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &FlightRecord> + ExactSizeIterator + '_ {
        let cap = self.records.len();
        let start = (self.next + cap - self.len) % cap;
        (0..self.len).map(move |i| &self.records[(start + i) % cap])
    }

    /// The newest record.
    pub fn last(&self) -> Option<&FlightRecord> {
        self.iter().next_back()
    }

    /// Becomes a copy of `other` (same capacity: no allocation).
    pub fn copy_from(&mut self, other: &FlightLog) {
        if self.records.len() == other.records.len() {
            self.records.copy_from_slice(&other.records);
        } else {
            self.records.clone_from(&other.records);
        }
        self.next = other.next;
        self.len = other.len;
    }

    /// Forgets every record.
    pub fn clear(&mut self) {
        self.next = 0;
        self.len = 0;
    }

    /// The records as JSON (an array, oldest first).
    pub fn to_json(&self) -> String {
        let records: Vec<&FlightRecord> = self.iter().collect();
        serde_json::to_string_pretty(&records).unwrap_or_else(|_| "[]".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(now_ns: u64) -> FlightRecord {
        FlightRecord {
            now_ns,
            ..FlightRecord::EMPTY
        }
    }

    #[test]
    fn keeps_the_newest_records_oldest_first() {
        let mut log = FlightLog::new(4);
        assert!(log.is_empty());
        for t in 1..=3 {
            log.push(at(t));
        }
        let times: Vec<u64> = log.iter().map(|r| r.now_ns).collect();
        assert_eq!(times, [1, 2, 3]);
        for t in 4..=10 {
            log.push(at(t));
        }
        let times: Vec<u64> = log.iter().map(|r| r.now_ns).collect();
        assert_eq!(times, [7, 8, 9, 10]);
        assert_eq!(log.last().map(|r| r.now_ns), Some(10));
        let mut copy = FlightLog::new(4);
        copy.copy_from(&log);
        log.push(at(11));
        let times: Vec<u64> = copy.iter().map(|r| r.now_ns).collect();
        assert_eq!(times, [7, 8, 9, 10], "a copy is frozen");
    }
}
