//! A GelSlim (or any UVC camera) read through OpenCV's `VideoCapture`.
//!
//! The device is opened by index (`/dev/videoN`) or by path (a device node or
//! a video file); the requested size and rate are asked of the driver, and
//! frames that still arrive at another size are resized (area filter) to the
//! configured one, so downstream code always sees the size it was built
//! for. When a read fails (cable pulled, driver hiccup, end of a file) the
//! sensor closes the device and reopens it, up to a configured number of
//! attempts with a growing pause, before it reports an error. For a file,
//! reopening starts it again from the beginning.

use std::path::PathBuf;
use std::time::Duration;

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};

use super::TactileSensor;
use crate::clock::monotonic_ns;
use crate::error::{Error, Result};
use crate::frame::{Frame, GELSLIM_COLS, GELSLIM_ROWS, SensorId};

/// Where the frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSource {
    /// A camera index, as in `/dev/video<index>`.
    Index(u32),
    /// A device node or a video file.
    Path(PathBuf),
}

impl std::fmt::Display for CameraSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraSource::Index(i) => write!(f, "camera {i}"),
            CameraSource::Path(p) => write!(f, "{}", p.display()),
        }
    }
}

/// How to open and keep a camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// Which finger the camera belongs to.
    pub id: SensorId,
    /// The device or file.
    pub source: CameraSource,
    /// Rows of the frames handed out (and asked of the driver).
    pub rows: usize,
    /// Columns of the frames handed out (and asked of the driver).
    pub cols: usize,
    /// Frame rate asked of the driver, Hz; `None` keeps the driver's.
    pub fps: Option<f64>,
    /// Reopen attempts after a failed read before giving up.
    pub reconnect_attempts: u32,
    /// Pause before the first reopen; doubled for each further attempt.
    pub reconnect_backoff: Duration,
}

impl CameraConfig {
    /// A GelSlim 4.0 camera (320×427 at 30 Hz) with three reconnect
    /// attempts starting at 100 ms.
    pub fn new(id: SensorId, source: CameraSource) -> Self {
        CameraConfig {
            id,
            source,
            rows: GELSLIM_ROWS,
            cols: GELSLIM_COLS,
            fps: Some(30.0),
            reconnect_attempts: 3,
            reconnect_backoff: Duration::from_millis(100),
        }
    }
}

/// A camera sensor.
///
/// Time stamps, on [`monotonic_ns`]: `receive_ns` is when the frame
/// arrived. `capture_ns` is the driver's capture time where the backend
/// gives one on this clock (V4L2: the buffer's time stamp, which Linux
/// drivers take on `CLOCK_MONOTONIC`, read through `CAP_PROP_POS_MSEC`;
/// used when it is at most 1 s before arrival and not after it), else the
/// arrival time. A frame identical, byte for byte, to the one before (a
/// frozen camera or driver repeating its last buffer: a live image sensor
/// is never noise-free) keeps the previous frame's `capture_ns`, so the
/// controller's staleness watchdog sees it age.
pub struct CameraSensor {
    config: CameraConfig,
    capture: videoio::VideoCapture,
    /// The backend stamps buffers on the monotonic clock (V4L2).
    driver_stamps: bool,
    raw: Mat,
    rgb: Mat,
    resized: Mat,
    /// The previous frame's pixels and capture time (frozen-camera check).
    previous: Vec<u8>,
    previous_capture_ns: u64,
    next_seq: u64,
    reconnects: u64,
}

/// The capture time of a frame that arrived at `arrival_ns`, given the
/// driver's stamp in milliseconds on the monotonic clock (if any).
fn capture_time(driver_ms: Option<f64>, arrival_ns: u64) -> u64 {
    match driver_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 => {
            let ns = (ms * 1e6) as u64;
            if ns <= arrival_ns && arrival_ns - ns <= 1_000_000_000 {
                ns
            } else {
                arrival_ns
            }
        }
        _ => arrival_ns,
    }
}

impl CameraSensor {
    /// Opens the camera.
    ///
    /// Errors: the size is zero ([`crate::ErrorKind::InvalidArgument`]); the
    /// device or file cannot be opened ([`crate::ErrorKind::Sensor`]).
    pub fn open(config: CameraConfig) -> Result<Self> {
        crate::frame::RgbImage::check_dims("camera size", config.rows, config.cols)?;
        if let Some(fps) = config.fps {
            if !(fps.is_finite() && fps > 0.0) {
                return Err(Error::invalid(
                    "camera fps",
                    format!("{fps} must be positive"),
                ));
            }
        }
        let capture = open_capture(&config)?;
        Ok(CameraSensor {
            driver_stamps: stamps_on_monotonic(&capture),
            previous: vec![0; config.rows * config.cols * 3],
            previous_capture_ns: 0,
            config,
            capture,
            raw: Mat::default(),
            rgb: Mat::default(),
            resized: Mat::default(),
            next_seq: 0,
            reconnects: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// How many times the device has been reopened.
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    fn error(&self, reason: impl Into<String>) -> Error {
        Error::Sensor {
            sensor: format!("{} ({})", self.config.id, self.config.source),
            reason: reason.into(),
        }
    }

    /// One read; `Ok(false)` when the device gave no frame.
    fn grab(&mut self) -> Result<bool> {
        match self.capture.read(&mut self.raw) {
            Ok(true) if !self.raw.empty() => Ok(true),
            Ok(_) => Ok(false),
            Err(e) => Err(self.error(format!("read failed: {e}"))),
        }
    }

    fn reopen(&mut self, attempt: u32) -> Result<()> {
        let pause = self
            .config
            .reconnect_backoff
            .saturating_mul(1u32 << attempt.min(16));
        if !pause.is_zero() {
            std::thread::sleep(pause);
        }
        // Releasing a capture that already failed cannot fail usefully.
        let _ = self.capture.release();
        self.capture = open_capture(&self.config)?;
        self.driver_stamps = stamps_on_monotonic(&self.capture);
        self.reconnects += 1;
        Ok(())
    }

    /// Converts the raw BGR (or gray) frame to RGB at the configured size and
    /// copies it into `frame`.
    fn convert_into(&mut self, frame: &mut Frame) -> Result<()> {
        let cv = |what: &str, e: opencv::Error| format!("{what}: {e}");
        let code = match self.raw.channels() {
            1 => imgproc::COLOR_GRAY2RGB,
            3 => imgproc::COLOR_BGR2RGB,
            4 => imgproc::COLOR_BGRA2RGB,
            n => return Err(self.error(format!("frame has {n} channels"))),
        };
        if self.raw.depth() != opencv::core::CV_8U {
            return Err(self.error("frame is not 8-bit"));
        }
        imgproc::cvt_color_def(&self.raw, &mut self.rgb, code)
            .map_err(|e| self.error(cv("colour conversion", e)))?;
        let (rows, cols) = (self.config.rows as i32, self.config.cols as i32);
        let out = if self.rgb.rows() != rows || self.rgb.cols() != cols {
            imgproc::resize(
                &self.rgb,
                &mut self.resized,
                Size::new(cols, rows),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )
            .map_err(|e| self.error(cv("resize", e)))?;
            &self.resized
        } else {
            &self.rgb
        };
        let bytes = out
            .data_bytes()
            .map_err(|e| self.error(cv("frame data", e)))?;
        let dst = frame.image.as_bytes_mut();
        if bytes.len() != dst.len() {
            return Err(Error::shape(
                "camera frame buffer",
                format!("{} bytes", bytes.len()),
                format!("{} bytes", dst.len()),
            ));
        }
        dst.copy_from_slice(bytes);
        Ok(())
    }
}

/// Whether the backend's `CAP_PROP_POS_MSEC` is the driver's buffer time
/// stamp on the monotonic clock (V4L2); for files it is the position in
/// the file, for other backends unspecified.
fn stamps_on_monotonic(capture: &videoio::VideoCapture) -> bool {
    capture.get_backend_name().is_ok_and(|name| name == "V4L2")
}

fn open_capture(config: &CameraConfig) -> Result<videoio::VideoCapture> {
    let fail = |reason: String| Error::Sensor {
        sensor: format!("{} ({})", config.id, config.source),
        reason,
    };
    let mut capture = match &config.source {
        CameraSource::Index(i) => videoio::VideoCapture::new(*i as i32, videoio::CAP_ANY),
        CameraSource::Path(p) => {
            if !p.exists() {
                return Err(fail("no such device or file".into()));
            }
            videoio::VideoCapture::from_file(p, videoio::CAP_ANY)
        }
    }
    .map_err(|e| fail(format!("cannot open: {e}")))?;
    if !capture.is_opened().unwrap_or(false) {
        return Err(fail("cannot open (no backend accepted it)".into()));
    }
    // Requests only: drivers pick the nearest mode they have, and files
    // ignore them; frames are resized on arrival if need be.
    let _ = capture.set(videoio::CAP_PROP_FRAME_WIDTH, config.cols as f64);
    let _ = capture.set(videoio::CAP_PROP_FRAME_HEIGHT, config.rows as f64);
    if let Some(fps) = config.fps {
        let _ = capture.set(videoio::CAP_PROP_FPS, fps);
    }
    Ok(capture)
}

impl TactileSensor for CameraSensor {
    fn id(&self) -> SensorId {
        self.config.id
    }

    fn image_size(&self) -> (usize, usize) {
        (self.config.rows, self.config.cols)
    }

    fn read_into(&mut self, frame: &mut Frame) -> Result<()> {
        crate::fault_injection::check(crate::fault_injection::Stage::Sensor);
        frame
            .image
            .check_size("camera frame buffer", self.config.rows, self.config.cols)?;
        let mut attempt = 0;
        loop {
            let mut failure = match self.grab() {
                Ok(true) => break,
                Ok(false) => "no frame (device gone or end of file)".to_string(),
                Err(e) => e.to_string(),
            };
            // Reopen until the device is back or the attempts run out.
            loop {
                if attempt >= self.config.reconnect_attempts {
                    return Err(self.error(format!(
                        "{failure}; gave up after {attempt} reconnect attempts"
                    )));
                }
                attempt += 1;
                match self.reopen(attempt - 1) {
                    Ok(()) => break,
                    Err(e) => failure = e.to_string(),
                }
            }
        }
        let now = monotonic_ns();
        let driver_ms = if self.driver_stamps {
            self.capture.get(videoio::CAP_PROP_POS_MSEC).ok()
        } else {
            None
        };
        self.convert_into(frame)?;
        let pixels = frame.image.as_bytes();
        let frozen = self.next_seq > 0 && pixels == self.previous.as_slice();
        let capture_ns = if frozen {
            self.previous_capture_ns
        } else {
            capture_time(driver_ms, now)
        };
        self.previous.copy_from_slice(pixels);
        self.previous_capture_ns = capture_ns;
        frame.sensor = self.config.id;
        frame.seq = self.next_seq;
        frame.capture_ns = capture_ns;
        frame.receive_ns = now;
        self.next_seq += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::capture_time;

    #[test]
    fn the_driver_stamp_is_used_only_when_it_is_plausible() {
        let arrival = 5_000_000_000u64;
        assert_eq!(capture_time(Some(4_990.0), arrival), 4_990_000_000);
        assert_eq!(capture_time(None, arrival), arrival);
        // From the future, more than a second old, zero, NaN: arrival.
        for bad in [5_001.0, 3_000.0, 0.0, f64::NAN] {
            assert_eq!(capture_time(Some(bad), arrival), arrival, "{bad}");
        }
    }
}
