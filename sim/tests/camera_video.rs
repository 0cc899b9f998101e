//! The camera sensor over OpenCV `VideoCapture`, fed a video file that the
//! test writes with OpenCV's `VideoWriter` from synthetic GelSlim frames.
#![cfg(feature = "opencv")]

mod video_common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use tactile::ErrorKind;
use tactile::frame::{Frame, RgbImage, SensorId};
use tactile::perception::gray::rgb_to_gray;
use tactile::sensor::TactileSensor;
use tactile::sensor::camera::{CameraConfig, CameraSensor, CameraSource};
use tactile_sim::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};
use video_common::write_video;

const FRAMES: usize = 6;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tactile-camera-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Synthetic frames with a growing shear, so consecutive frames differ.
fn synthetic_frames(rows: usize, cols: usize) -> Vec<RgbImage> {
    let mut gel =
        SyntheticGelSlim::new(SyntheticConfig::with_size(SensorId::Left, 4, rows, cols)).unwrap();
    (0..FRAMES)
        .map(|k| {
            gel.set_load(ContactLoad {
                shear: [k as f64, 0.0],
                ..ContactLoad::default()
            });
            gel.read().unwrap().image
        })
        .collect()
}

/// Mean absolute difference of the gray images (MJPEG subsamples colour, so
/// luma, which is what perception uses, is the fair comparison).
fn mean_abs_diff(a: &RgbImage, b: &RgbImage) -> f64 {
    let gray = |img: &RgbImage| {
        let mut g = vec![0u8; img.rows() * img.cols()];
        rgb_to_gray(img.as_bytes(), &mut g);
        g
    };
    let (a, b) = (gray(a), gray(b));
    a.iter()
        .zip(&b)
        .map(|(&x, &y)| f64::from(x.abs_diff(y)))
        .sum::<f64>()
        / a.len() as f64
}

fn config(path: &Path) -> CameraConfig {
    CameraConfig {
        reconnect_backoff: Duration::ZERO,
        ..CameraConfig::new(SensorId::Left, CameraSource::Path(path.to_path_buf()))
    }
}

#[test]
fn reads_back_the_frames_it_was_given() {
    let frames = synthetic_frames(320, 427);
    let path = scratch("gelslim.avi");
    write_video(&path, &frames, 30.0);
    let mut camera = CameraSensor::open(config(&path)).unwrap();
    assert_eq!(camera.image_size(), (320, 427));
    let mut frame = Frame::blank(SensorId::Left, 320, 427);
    let mut last_ns = 0;
    for (k, want) in frames.iter().enumerate() {
        camera.read_into(&mut frame).unwrap();
        assert_eq!(frame.seq, k as u64);
        assert!(frame.capture_ns > last_ns);
        last_ns = frame.capture_ns;
        // MJPEG is lossy; the right frame is far closer than its neighbours.
        let own = mean_abs_diff(&frame.image, want);
        assert!(own < 2.0, "frame {k}: mean abs diff {own}");
        for (j, other) in frames.iter().enumerate() {
            if j != k {
                assert!(
                    mean_abs_diff(&frame.image, other) > own,
                    "frame {k} looks like frame {j}"
                );
            }
        }
    }
    assert_eq!(camera.reconnects(), 0);
}

/// A camera repeating its last image (frozen sensor, driver replaying a
/// buffer) keeps that image's capture time, so the controller sees it age
/// and goes stale; the arrival times go on.
#[test]
fn a_frozen_camera_keeps_its_last_capture_time() {
    let mut frames = synthetic_frames(320, 427);
    let last = frames.last().unwrap().clone();
    frames.extend(std::iter::repeat_n(last, 4));
    let path = scratch("frozen.avi");
    write_video(&path, &frames, 30.0);
    let mut camera = CameraSensor::open(config(&path)).unwrap();
    let mut frame = Frame::blank(SensorId::Left, 320, 427);
    let stamps: Vec<(u64, u64)> = (0..frames.len())
        .map(|_| {
            camera.read_into(&mut frame).unwrap();
            (frame.capture_ns, frame.receive_ns)
        })
        .collect();
    let live = frames.len() - 4;
    for w in stamps[..live].windows(2) {
        assert!(w[1].0 > w[0].0, "live frames: new capture times {stamps:?}");
    }
    for (k, s) in stamps[live..].iter().enumerate() {
        assert_eq!(s.0, stamps[live - 1].0, "repeat {k}: {stamps:?}");
    }
    for w in stamps.windows(2) {
        assert!(w[1].1 > w[0].1, "arrival times always advance");
    }
}

#[test]
fn frames_of_another_size_are_resized_to_the_configured_one() {
    let frames = synthetic_frames(160, 214);
    let path = scratch("small.avi");
    write_video(&path, &frames, 30.0);
    let mut camera = CameraSensor::open(config(&path)).unwrap();
    let frame = camera.read().unwrap();
    assert_eq!(frame.image.size(), (320, 427));
}

#[test]
fn end_of_file_reconnects_and_starts_again() {
    let frames = synthetic_frames(320, 427);
    let path = scratch("loop.avi");
    write_video(&path, &frames, 30.0);
    let mut camera = CameraSensor::open(config(&path)).unwrap();
    let first = camera.read().unwrap();
    for _ in 1..FRAMES {
        camera.read().unwrap();
    }
    // The file is exhausted: the sensor reopens it and starts again.
    let again = camera.read().unwrap();
    assert_eq!(camera.reconnects(), 1);
    assert_eq!(again.seq, FRAMES as u64, "sequence numbers keep counting");
    assert!(mean_abs_diff(&again.image, &first.image) < 0.5);
}

#[test]
fn without_reconnect_attempts_end_of_file_is_an_error() {
    let frames = synthetic_frames(64, 80);
    let path = scratch("once.avi");
    write_video(&path, &frames[..2], 30.0);
    let mut camera = CameraSensor::open(CameraConfig {
        rows: 64,
        cols: 80,
        reconnect_attempts: 0,
        ..config(&path)
    })
    .unwrap();
    camera.read().unwrap();
    camera.read().unwrap();
    let err = camera.read().unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Sensor);
    assert!(err.to_string().contains("once.avi"), "{err}");
}

#[test]
fn a_file_removed_while_open_fails_after_the_attempts() {
    let frames = synthetic_frames(64, 80);
    let path = scratch("gone.avi");
    write_video(&path, &frames[..1], 30.0);
    let mut camera = CameraSensor::open(CameraConfig {
        rows: 64,
        cols: 80,
        ..config(&path)
    })
    .unwrap();
    camera.read().unwrap();
    std::fs::remove_file(&path).unwrap();
    let err = camera.read().unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Sensor);
    assert!(
        err.to_string()
            .contains("gave up after 3 reconnect attempts"),
        "{err}"
    );
}

#[test]
fn missing_and_unreadable_sources_are_clear_errors() {
    let err = CameraSensor::open(config(Path::new("/nonexistent/gelslim.avi")))
        .err()
        .unwrap();
    assert_eq!(err.kind(), ErrorKind::Sensor);
    assert!(
        err.to_string().contains("/nonexistent/gelslim.avi"),
        "{err}"
    );
    let junk = scratch("junk.avi");
    std::fs::write(&junk, b"not a video at all").unwrap();
    assert!(CameraSensor::open(config(&junk)).is_err());
    let err = CameraSensor::open(CameraConfig {
        rows: 0,
        ..config(&junk)
    })
    .err()
    .unwrap();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument);
}
