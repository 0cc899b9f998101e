//! Tactile sensors: the [`TactileSensor`] trait, a synchronised left/right
//! [`SensorPair`] with explicit tare, and a camera through OpenCV
//! (`camera`, feature `opencv`). The synthetic GelSlim, the ground truth
//! of the tests and simulations, is in the `tactile-sim` crate.

#[cfg(feature = "opencv")]
pub mod camera;
mod pair;

pub use pair::{FramePair, SensorPair, SyncConfig};

use crate::error::Result;
use crate::frame::{Frame, SensorId};

/// A source of tactile frames.
///
/// One required method, [`TactileSensor::read_into`], which blocks until the
/// next frame and writes it into a caller-owned [`Frame`] (reusing its
/// buffer, so a warm read need not allocate). Frames of one sensor have
/// increasing sequence numbers and capture timestamps.
pub trait TactileSensor: Send {
    /// Which finger the sensor is on.
    fn id(&self) -> SensorId;

    /// `(rows, cols)` of every frame.
    fn image_size(&self) -> (usize, usize);

    /// Waits for the next frame and writes it into `frame`.
    ///
    /// Errors: the device failed and could not be recovered
    /// ([`crate::ErrorKind::Sensor`]).
    fn read_into(&mut self, frame: &mut Frame) -> Result<()>;

    /// Reads the next frame into a new [`Frame`].
    fn read(&mut self) -> Result<Frame> {
        let (rows, cols) = self.image_size();
        let mut frame = Frame::blank(self.id(), rows, cols);
        self.read_into(&mut frame)?;
        Ok(frame)
    }
}

impl<S: TactileSensor + ?Sized> TactileSensor for Box<S> {
    fn id(&self) -> SensorId {
        (**self).id()
    }

    fn image_size(&self) -> (usize, usize) {
        (**self).image_size()
    }

    fn read_into(&mut self, frame: &mut Frame) -> Result<()> {
        (**self).read_into(frame)
    }
}
