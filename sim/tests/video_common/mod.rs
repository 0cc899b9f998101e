//! Writing video files of synthetic frames, for the tests that read them
//! back through OpenCV's VideoCapture as a camera (sim's camera_video, the
//! CLI's calibration from cameras).

use std::path::Path;

use opencv::core::{CV_8UC3, Mat, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use tactile::frame::RgbImage;

/// Writes `frames` as an MJPG AVI (OpenCV's built-in codec, no FFmpeg needed).
pub fn write_video(path: &Path, frames: &[RgbImage], fps: f64) {
    let (rows, cols) = frames[0].size();
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    // OpenCV's own MJPEG writer honours the quality setting.
    let mut writer = videoio::VideoWriter::new_with_backend(
        path,
        videoio::CAP_OPENCV_MJPEG,
        fourcc,
        fps,
        Size::new(cols as i32, rows as i32),
        true,
    )
    .unwrap();
    assert!(
        writer.is_opened().unwrap(),
        "VideoWriter could not open {}",
        path.display()
    );
    writer
        .set(videoio::VIDEOWRITER_PROP_QUALITY, 100.0)
        .unwrap();
    for image in frames {
        let mut rgb =
            Mat::new_rows_cols_with_default(rows as i32, cols as i32, CV_8UC3, Scalar::all(0.0))
                .unwrap();
        rgb.data_bytes_mut()
            .unwrap()
            .copy_from_slice(image.as_bytes());
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&rgb, &mut bgr, imgproc::COLOR_RGB2BGR).unwrap();
        writer.write(&bgr).unwrap();
    }
    writer.release().unwrap();
}
