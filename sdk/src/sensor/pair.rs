//! Left and right sensors read as one synchronised pair, and the base frames
//! captured at grasp (tare).

use super::TactileSensor;
use crate::error::{Error, Result};
use crate::frame::{Frame, SensorId};

/// How close two frames' capture times must be to count as one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncConfig {
    /// Largest accepted capture-time difference, nanoseconds. Default 5 ms
    /// (a third of a 60 Hz frame).
    pub tolerance_ns: u64,
    /// Reads allowed to catch the lagging sensor up before giving up.
    pub max_reads: u32,
}

impl Default for SyncConfig {
    fn default() -> Self {
        SyncConfig {
            tolerance_ns: 5_000_000,
            max_reads: 8,
        }
    }
}

/// One left and one right frame captured within the sync tolerance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FramePair {
    /// The left sensor's frame.
    pub left: Frame,
    /// The right sensor's frame.
    pub right: Frame,
}

impl FramePair {
    /// Capture-time difference, nanoseconds.
    pub fn skew_ns(&self) -> u64 {
        self.left.capture_ns.abs_diff(self.right.capture_ns)
    }
}

/// Two sensors read together, with explicit base-frame capture.
///
/// [`SensorPair::read`] returns the next pair whose capture times agree
/// within [`SyncConfig::tolerance_ns`], reading the lagging sensor again
/// (dropping its stale frame) until they do. [`SensorPair::tare`] reads such
/// a pair and keeps it as the base; calling it again re-tares.
///
/// Generic over the two sensor types so the owner of, say, two synthetic
/// sensors can still reach them ([`SensorPair::sensors_mut`]); the defaults
/// are boxed trait objects, for sensors chosen at run time.
pub struct SensorPair<L = Box<dyn TactileSensor>, R = Box<dyn TactileSensor>> {
    left: L,
    right: R,
    config: SyncConfig,
    current: FramePair,
    base: Option<FramePair>,
    tares: u32,
    dropped: u64,
}

impl<L: TactileSensor, R: TactileSensor> SensorPair<L, R> {
    /// Pairs two sensors. They must be a left and a right sensor of one size.
    pub fn new(left: L, right: R, config: SyncConfig) -> Result<Self> {
        if left.id() != SensorId::Left || right.id() != SensorId::Right {
            return Err(Error::invalid(
                "sensor pair",
                format!(
                    "got a {} and a {} sensor, need left then right",
                    left.id(),
                    right.id()
                ),
            ));
        }
        let (rows, cols) = left.image_size();
        if right.image_size() != (rows, cols) {
            let (rr, rc) = right.image_size();
            return Err(Error::shape(
                "right sensor images",
                format!("{rows}x{cols} (as the left sensor)"),
                format!("{rr}x{rc}"),
            ));
        }
        Ok(SensorPair {
            left,
            right,
            config,
            current: FramePair {
                left: Frame::blank(SensorId::Left, rows, cols),
                right: Frame::blank(SensorId::Right, rows, cols),
            },
            base: None,
            tares: 0,
            dropped: 0,
        })
    }

    /// `(rows, cols)` of both sensors' frames.
    pub fn image_size(&self) -> (usize, usize) {
        self.left.image_size()
    }

    /// Reads the next synchronised pair.
    ///
    /// Errors: either sensor fails ([`crate::ErrorKind::Sensor`]); the frames
    /// stay apart after [`SyncConfig::max_reads`] reads
    /// ([`crate::ErrorKind::Unsynchronised`]).
    pub fn read(&mut self) -> Result<&FramePair> {
        self.left.read_into(&mut self.current.left)?;
        self.right.read_into(&mut self.current.right)?;
        let mut reads = 2;
        while self.current.skew_ns() > self.config.tolerance_ns {
            if reads >= self.config.max_reads {
                return Err(Error::Unsynchronised {
                    skew_ns: self.current.skew_ns(),
                    tolerance_ns: self.config.tolerance_ns,
                    attempts: reads,
                });
            }
            // The older frame is stale: replace it with its sensor's next one.
            if self.current.left.capture_ns < self.current.right.capture_ns {
                self.left.read_into(&mut self.current.left)?;
            } else {
                self.right.read_into(&mut self.current.right)?;
            }
            self.dropped += 1;
            reads += 1;
        }
        Ok(&self.current)
    }

    /// Reads a synchronised pair and keeps it as the base (undeformed) pair.
    /// Call again to re-tare, for example after re-grasping.
    pub fn tare(&mut self) -> Result<&FramePair> {
        let pair = self.read()?.clone();
        self.tares += 1;
        Ok(self.base.insert(pair))
    }

    /// The base pair of the last tare, if any.
    pub fn base(&self) -> Option<&FramePair> {
        self.base.as_ref()
    }

    /// How many times [`SensorPair::tare`] has succeeded.
    pub fn tare_count(&self) -> u32 {
        self.tares
    }

    /// Frames dropped to keep the pair synchronised.
    pub fn dropped_frames(&self) -> u64 {
        self.dropped
    }

    /// The sensors, for configuration (a synthetic sensor's load, say).
    pub fn sensors_mut(&mut self) -> (&mut L, &mut R) {
        (&mut self.left, &mut self.right)
    }
}
