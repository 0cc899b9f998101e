//! Images and frames: the data contract between sensors and perception.
//!
//! A frame is an 8-bit RGB image, row-major, with the sensor it came from, a
//! sequence number and two monotonic timestamps (docs/src/model-contract.md "images").

use std::fmt;

use crate::error::{Error, Result};

/// Rows of a GelSlim 4.0 image.
pub const GELSLIM_ROWS: usize = 320;
/// Columns of a GelSlim 4.0 image.
pub const GELSLIM_COLS: usize = 427;

/// Which finger a sensor sits on. Left and right follow the tool frame: y
/// points from the right finger to the left one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SensorId {
    /// The finger on +y of the tool frame.
    Left,
    /// The finger on −y of the tool frame.
    Right,
}

impl SensorId {
    /// Both sides, left first (the order of every tensor).
    pub const BOTH: [SensorId; 2] = [SensorId::Left, SensorId::Right];

    /// `"left"` or `"right"`.
    pub fn name(self) -> &'static str {
        match self {
            SensorId::Left => "left",
            SensorId::Right => "right",
        }
    }

    /// 0 for left, 1 for right: the side's position in tensors.
    pub fn index(self) -> usize {
        match self {
            SensorId::Left => 0,
            SensorId::Right => 1,
        }
    }
}

impl fmt::Display for SensorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An owned 8-bit RGB image, row-major, three bytes a pixel, no padding.
#[derive(Clone, PartialEq, Eq)]
pub struct RgbImage {
    rows: usize,
    cols: usize,
    data: Vec<u8>,
}

/// The largest image side the SDK takes, pixels. GelSlim 4.0 streams
/// 640x480 (the shipped models take 320x427); 4096 leaves room for any
/// camera a fingertip carries while keeping every buffer well inside memory.
pub const MAX_IMAGE_SIDE: usize = 4096;

impl RgbImage {
    /// Checks image dimensions before anything is allocated for them:
    /// both sides between 1 and [`MAX_IMAGE_SIDE`].
    ///
    /// Errors: [`crate::ErrorKind::InvalidArgument`] naming `what`.
    pub fn check_dims(what: &'static str, rows: usize, cols: usize) -> Result<()> {
        if (1..=MAX_IMAGE_SIDE).contains(&rows) && (1..=MAX_IMAGE_SIDE).contains(&cols) {
            Ok(())
        } else {
            Err(Error::invalid(
                what,
                format!("{rows}x{cols}: each side must be 1 to {MAX_IMAGE_SIDE} pixels"),
            ))
        }
    }

    /// A black image.
    pub fn new(rows: usize, cols: usize) -> Self {
        RgbImage {
            rows,
            cols,
            data: vec![0; rows * cols * 3],
        }
    }

    /// Wraps pixel data, checking its length.
    pub fn from_vec(rows: usize, cols: usize, data: Vec<u8>) -> Result<Self> {
        if rows == 0 || cols == 0 {
            return Err(Error::invalid("image size", format!("{rows}x{cols}")));
        }
        if data.len() != rows * cols * 3 {
            return Err(Error::shape(
                "image data",
                format!("{} bytes ({rows}x{cols}x3)", rows * cols * 3),
                format!("{} bytes", data.len()),
            ));
        }
        Ok(RgbImage { rows, cols, data })
    }

    /// Number of rows (the image height).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (the image width).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `(rows, cols)`.
    pub fn size(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// The pixels, `[row][col][r, g, b]` flattened.
    pub fn as_bytes(&self) -> &[u8] {
        &self.data
    }

    /// The pixels, mutable.
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// Gives up the pixel buffer.
    pub fn into_vec(self) -> Vec<u8> {
        self.data
    }

    /// Copies `other` into `self` without reallocating when sizes match.
    pub fn copy_from(&mut self, other: &RgbImage) {
        self.rows = other.rows;
        self.cols = other.cols;
        self.data.clear();
        self.data.extend_from_slice(&other.data);
    }

    /// Checks the image is `rows` × `cols`; `what` names it in the error
    /// ([`crate::ErrorKind::Shape`]).
    pub fn check_size(&self, what: &'static str, rows: usize, cols: usize) -> Result<()> {
        if self.rows != rows || self.cols != cols {
            return Err(Error::shape(
                what,
                format!("{rows}x{cols}"),
                format!("{}x{}", self.rows, self.cols),
            ));
        }
        Ok(())
    }
}

impl fmt::Debug for RgbImage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "RgbImage({}x{})", self.rows, self.cols)
    }
}

/// One image from one tactile sensor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// The sensor that produced it.
    pub sensor: SensorId,
    /// Counts up from 0 for each sensor; a gap means dropped frames.
    pub seq: u64,
    /// When the sensor captured the image, monotonic nanoseconds.
    pub capture_ns: u64,
    /// When the host received it, monotonic nanoseconds.
    pub receive_ns: u64,
    /// The image.
    pub image: RgbImage,
}

impl Frame {
    /// An empty frame of the given size, to be filled by a sensor.
    pub fn blank(sensor: SensorId, rows: usize, cols: usize) -> Self {
        Frame {
            sensor,
            seq: 0,
            capture_ns: 0,
            receive_ns: 0,
            image: RgbImage::new(rows, cols),
        }
    }
}
