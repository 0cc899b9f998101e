//! Sensors: the synthetic GelSlim (ground truth without hardware) and a
//! camera through OpenCV.

use std::ffi::c_char;

use sdk::frame::Frame;
use sdk::sensor::TactileSensor;
use sdk::sensor::camera::{CameraConfig, CameraSensor, CameraSource};
use tactile_sim::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};

use crate::args::{out, slice_mut, string};
use crate::handle::{self, Kind};
use crate::pipeline::side;
use crate::status::{Failure, FfiResult, guard, tactile_status};

/// What came with a frame.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct tactile_frame_info {
    /// Sequence number (increasing, may skip).
    pub seq: u64,
    /// Capture time, ns.
    pub capture_ns: u64,
    /// Host receive time, ns.
    pub receive_ns: u64,
}

/// A synthetic GelSlim. Opaque.
pub struct tactile_synthetic {
    sensor: SyntheticGelSlim,
    frame: Frame,
}

/// A camera sensor. Opaque.
pub struct tactile_camera {
    sensor: CameraSensor,
    frame: Frame,
}

fn read_frame(
    sensor: &mut dyn TactileSensor,
    frame: &mut Frame,
    rgb: *mut u8,
    len: usize,
    info: *mut tactile_frame_info,
) -> FfiResult {
    let want = frame.image.as_bytes().len();
    if len != want {
        return Err(Failure::new(
            crate::status::TACTILE_ERR_SHAPE,
            format!(
                "buffer has {len} bytes, a frame has {want} ({}x{}x3)",
                frame.image.rows(),
                frame.image.cols()
            ),
        ));
    }
    // SAFETY: writable for `len` bytes, as the public functions document.
    let dst = unsafe { slice_mut(rgb, len, "rgb") }?;
    sensor.read_into(frame)?;
    dst.copy_from_slice(frame.image.as_bytes());
    // SAFETY: NULL or writable, as documented.
    if let Some(info) = unsafe { info.as_mut() } {
        *info = tactile_frame_info {
            seq: frame.seq,
            capture_ns: frame.capture_ns,
            receive_ns: frame.receive_ns,
        };
    }
    Ok(())
}

/// A synthetic GelSlim on `side` (`TACTILE_SIDE_*`), `rows x cols`,
/// deterministic by `seed`, in virtual time (30 Hz stamps from 0). On
/// failure `*out` is NULL. Thread safety: any thread.
///
/// # Safety
/// `out` writable for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_synthetic_new(
    side: u32,
    seed: u64,
    rows: u32,
    cols: u32,
    out_sensor: *mut *mut tactile_synthetic,
) -> tactile_status {
    guard("tactile_synthetic_new", || {
        // SAFETY: writable as documented.
        let out_sensor = unsafe { out(out_sensor, "out") }?;
        *out_sensor = std::ptr::null_mut();
        let id = self::side(side)?;
        sdk::frame::RgbImage::check_dims("synthetic image size", rows as usize, cols as usize)?;
        let sensor = SyntheticGelSlim::new(SyntheticConfig::with_size(
            id,
            seed,
            rows as usize,
            cols as usize,
        ))?;
        let frame = Frame::blank(id, rows as usize, cols as usize);
        *out_sensor = handle::register(Kind::Synthetic, tactile_synthetic { sensor, frame })?;
        Ok(())
    })
}

/// Frees a synthetic sensor; NULL or a dead handle is ignored.
/// Thread safety: not while another call uses the handle.
#[unsafe(no_mangle)]
pub extern "C" fn tactile_synthetic_free(sensor: *mut tactile_synthetic) {
    let _ = guard("tactile_synthetic_free", || {
        drop(handle::release(Kind::Synthetic, sensor));
        Ok(())
    });
}

/// Sets the load the next frames show, in the gel's own frame: tangential
/// force along image u (columns) and v (rows), N; normal force, N; torsion
/// about the gel normal, N m. Thread safety: one call at a time per handle.
/// # Safety
/// The handle's threading rule above.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_synthetic_set_load(
    sensor: *mut tactile_synthetic,
    shear_u: f64,
    shear_v: f64,
    normal: f64,
    torsion: f64,
) -> tactile_status {
    guard("tactile_synthetic_set_load", || {
        // SAFETY: a live handle, one call at a time.
        let s = unsafe { handle::get(Kind::Synthetic, sensor, "sensor") }?;
        if ![shear_u, shear_v, normal, torsion]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_NON_FINITE,
                "load has NaN or infinity",
            ));
        }
        s.sensor.set_load(ContactLoad {
            shear: [shear_u, shear_v],
            normal,
            torsion,
        });
        Ok(())
    })
}

/// Renders the next frame into `rgb` (`len` bytes, exactly rows x cols x 3)
/// and its stamps into `info` (may be NULL). Thread safety: one call at a
/// time per handle.
///
/// # Safety
/// `rgb` writable for `len` bytes; `info` NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_synthetic_read(
    sensor: *mut tactile_synthetic,
    rgb: *mut u8,
    len: usize,
    info: *mut tactile_frame_info,
) -> tactile_status {
    guard("tactile_synthetic_read", || {
        // SAFETY: a live handle, one call at a time.
        let s = unsafe { handle::get(Kind::Synthetic, sensor, "sensor") }?;
        read_frame(&mut s.sensor, &mut s.frame, rgb, len, info)
    })
}

/// Opens a camera: `path` (a device node or a video file) or, when `path`
/// is NULL, `/dev/video<index>`; frames are delivered as `rows x cols` RGB
/// (resized if the device gives another size) on `side`. Reconnects up to
/// three times on a failed read. On failure `*out` is NULL. Thread
/// safety: any thread.
///
/// # Safety
/// `path` NULL or NUL-terminated; `out` writable for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_camera_open(
    path: *const c_char,
    index: u32,
    side: u32,
    rows: u32,
    cols: u32,
    out_camera: *mut *mut tactile_camera,
) -> tactile_status {
    guard("tactile_camera_open", || {
        // SAFETY: writable as documented.
        let out_camera = unsafe { out(out_camera, "out") }?;
        *out_camera = std::ptr::null_mut();
        let id = self::side(side)?;
        let source = if path.is_null() {
            CameraSource::Index(index)
        } else {
            // SAFETY: NUL-terminated as documented.
            CameraSource::Path(unsafe { string(path, "path") }?.into())
        };
        sdk::frame::RgbImage::check_dims("camera image size", rows as usize, cols as usize)?;
        let config = CameraConfig {
            rows: rows as usize,
            cols: cols as usize,
            ..CameraConfig::new(id, source)
        };
        let sensor = CameraSensor::open(config)?;
        let frame = Frame::blank(id, rows as usize, cols as usize);
        *out_camera = handle::register(Kind::Camera, tactile_camera { sensor, frame })?;
        Ok(())
    })
}

/// Frees a camera; NULL or a dead handle is ignored. Thread safety: not
/// while another call uses the handle.
#[unsafe(no_mangle)]
pub extern "C" fn tactile_camera_free(camera: *mut tactile_camera) {
    let _ = guard("tactile_camera_free", || {
        drop(handle::release(Kind::Camera, camera));
        Ok(())
    });
}

/// Waits for the next frame and copies it into `rgb` (`len` bytes, exactly
/// rows x cols x 3); stamps into `info` (may be NULL). Blocks up to a frame
/// period (longer while reconnecting). Thread safety: one call at a time
/// per handle.
///
/// # Safety
/// `rgb` writable for `len` bytes; `info` NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_camera_read(
    camera: *mut tactile_camera,
    rgb: *mut u8,
    len: usize,
    info: *mut tactile_frame_info,
) -> tactile_status {
    guard("tactile_camera_read", || {
        // SAFETY: a live handle, one call at a time.
        let c = unsafe { handle::get(Kind::Camera, camera, "camera") }?;
        read_frame(&mut c.sensor, &mut c.frame, rgb, len, info)
    })
}
