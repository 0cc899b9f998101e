//! Recording from a host (frames and robot state pushed through the API)
//! and replaying recordings, in MCAP with ROS 2 messages.

use std::ffi::c_char;
use std::sync::Arc;

use sdk::frame::{Frame, RgbImage};
use sdk::record::{Pacing, Recorder, RecorderOptions, Recording, ReplaySensor};
use sdk::sensor::TactileSensor;

use crate::args::{out, slice, slice_mut, string};
use crate::handle::{self, Kind};
use crate::pipeline::side;
use crate::sensor::tactile_frame_info;
use crate::status::{Failure, FfiResult, guard, tactile_status};

/// A recorder. Opaque.
pub struct tactile_recorder {
    recorder: Option<Recorder>,
    frame: Frame,
}

/// A replay of a recording. Opaque.
pub struct tactile_replay {
    left: ReplaySensor,
    right: ReplaySensor,
    recording: Arc<Recording>,
    frames: [Frame; 2],
}

/// Creates `path` (truncating it) and returns a recorder writing the
/// recording contract's topics. On failure `*out` is NULL. Thread safety:
/// any thread.
///
/// # Safety
/// `path` NUL-terminated; `out` writable for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_recorder_open(
    path: *const c_char,
    out_recorder: *mut *mut tactile_recorder,
) -> tactile_status {
    guard("tactile_recorder_open", || {
        // SAFETY: writable as documented.
        let out_recorder = unsafe { out(out_recorder, "out") }?;
        *out_recorder = std::ptr::null_mut();
        // SAFETY: NUL-terminated as documented.
        let path = unsafe { string(path, "path") }?;
        let recorder = Recorder::create(path, RecorderOptions::default())?;
        let frame = Frame::blank(sdk::frame::SensorId::Left, 1, 1);
        *out_recorder = handle::register(
            Kind::Recorder,
            tactile_recorder {
                recorder: Some(recorder),
                frame,
            },
        )?;
        Ok(())
    })
}

fn recorder_of(r: &mut tactile_recorder) -> FfiResult<&mut Recorder> {
    r.recorder.as_mut().ok_or_else(|| {
        Failure::new(
            crate::status::TACTILE_ERR_INVALID_ARGUMENT,
            "the recorder is closed",
        )
    })
}

/// Records one frame of `side` (`TACTILE_SIDE_*`): `rows x cols` RGB,
/// `len` bytes, captured and received at the given monotonic ns; non-zero
/// `is_base` records it as the side's base (tare) image. Thread safety:
/// one call at a time per handle.
///
/// # Safety
/// `rgb` readable for `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_recorder_write_frame(
    recorder: *mut tactile_recorder,
    side: u32,
    rgb: *const u8,
    len: usize,
    rows: u32,
    cols: u32,
    capture_ns: u64,
    receive_ns: u64,
    is_base: u32,
) -> tactile_status {
    guard("tactile_recorder_write_frame", || {
        // SAFETY: a live handle, one call at a time.
        let r = unsafe { handle::get(Kind::Recorder, recorder, "recorder") }?;
        let id = self::side(side)?;
        let (rows, cols) = (rows as usize, cols as usize);
        if len != rows * cols * 3 || len == 0 {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_SHAPE,
                format!("{len} bytes for a {rows}x{cols} RGB image"),
            ));
        }
        // SAFETY: readable for `len` bytes as documented.
        let data = unsafe { slice(rgb, len, "rgb") }?;
        if r.frame.image.size() != (rows, cols) {
            r.frame.image = RgbImage::new(rows, cols);
        }
        r.frame.image.as_bytes_mut().copy_from_slice(data);
        r.frame.sensor = id;
        r.frame.capture_ns = capture_ns;
        r.frame.receive_ns = receive_ns;
        let frame = std::mem::replace(&mut r.frame, Frame::blank(id, 1, 1));
        let result = if is_base != 0 {
            recorder_of(r)?.base_image(&frame)
        } else {
            recorder_of(r)?.image(&frame)
        };
        r.frame = frame;
        result?;
        Ok(())
    })
}

/// Records the robot's state at `t_ns`: end-effector velocity (tool frame,
/// m/s), position (base frame, m), orientation (quaternion x, y, z, w), and
/// the force at the fingers (tool frame, N). Each pointer may be NULL to
/// leave that topic out. Thread safety: one call at a time per handle.
///
/// # Safety
/// Non-NULL pointers readable for 3, 3, 4 and 3 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_recorder_write_state(
    recorder: *mut tactile_recorder,
    t_ns: u64,
    twist: *const f64,
    position: *const f64,
    orientation: *const f64,
    force: *const f64,
) -> tactile_status {
    guard("tactile_recorder_write_state", || {
        // SAFETY: a live handle, one call at a time.
        let r = unsafe { handle::get(Kind::Recorder, recorder, "recorder") }?;
        let rec = recorder_of(r)?;
        let three = |p: *const f64, what| -> FfiResult<Option<[f64; 3]>> {
            if p.is_null() {
                return Ok(None);
            }
            // SAFETY: three readable doubles as documented.
            let s = unsafe { slice(p, 3, what) }?;
            Ok(Some([s[0], s[1], s[2]]))
        };
        if let Some(v) = three(twist, "twist")? {
            rec.twist(t_ns, v)?;
        }
        if let Some(p) = three(position, "position")? {
            let q = if orientation.is_null() {
                [0.0, 0.0, 0.0, 1.0]
            } else {
                // SAFETY: four readable doubles as documented.
                let s = unsafe { slice(orientation, 4, "orientation") }?;
                [s[0], s[1], s[2], s[3]]
            };
            rec.pose(t_ns, p, q)?;
        }
        if let Some(f) = three(force, "force")? {
            rec.wrench(t_ns, f, [0.0; 3])?;
        }
        Ok(())
    })
}

/// Finishes the file (summary and index) and frees the recorder. A
/// recorder freed without this still finishes its file. Thread safety:
/// not while another call uses the handle.
#[unsafe(no_mangle)]
pub extern "C" fn tactile_recorder_close(recorder: *mut tactile_recorder) -> tactile_status {
    guard("tactile_recorder_close", || {
        let mut r = handle::release(Kind::Recorder, recorder).ok_or_else(|| {
            Failure::new(
                crate::status::TACTILE_ERR_INVALID_HANDLE,
                "recorder is not a live handle",
            )
        })?;
        if let Some(rec) = r.recorder.take() {
            rec.finish()?;
        }
        Ok(())
    })
}

/// Opens a recording for replay: `speed` 1 is real time, N is N times
/// faster, 0 is as fast as possible (frames then keep their recorded
/// stamps). A file cut short replays its readable part. On failure `*out`
/// is NULL. Thread safety: any thread.
///
/// # Safety
/// `path` NUL-terminated; `out` writable for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_replay_open(
    path: *const c_char,
    speed: f64,
    out_replay: *mut *mut tactile_replay,
) -> tactile_status {
    guard("tactile_replay_open", || {
        // SAFETY: writable as documented.
        let out_replay = unsafe { out(out_replay, "out") }?;
        *out_replay = std::ptr::null_mut();
        // SAFETY: NUL-terminated as documented.
        let path = unsafe { string(path, "path") }?;
        let pacing = if speed == 0.0 {
            Pacing::Fast
        } else {
            Pacing::Speed(speed)
        };
        let recording = Arc::new(Recording::open(path)?);
        let (left, right) = ReplaySensor::pair(recording.clone(), pacing)?;
        let (rows, cols) = recording.image_size().unwrap_or((1, 1));
        let frames = [
            Frame::blank(sdk::frame::SensorId::Left, rows, cols),
            Frame::blank(sdk::frame::SensorId::Right, rows, cols),
        ];
        *out_replay = handle::register(
            Kind::Replay,
            tactile_replay {
                left,
                right,
                recording,
                frames,
            },
        )?;
        Ok(())
    })
}

/// The recording's image size and frames per side (`pairs`: the smaller
/// count), and whether it was cut short (`truncated` non-zero). Any pointer
/// may be NULL. Thread safety: one call at a time per handle.
///
/// # Safety
/// Non-NULL pointers writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_replay_info(
    replay: *const tactile_replay,
    rows: *mut u32,
    cols: *mut u32,
    pairs: *mut u64,
    truncated: *mut u32,
) -> tactile_status {
    guard("tactile_replay_info", || {
        // SAFETY: a live handle, one call at a time.
        let r = unsafe { handle::get_ref(Kind::Replay, replay, "replay") }?;
        let (h, w) = r.recording.image_size().unwrap_or((0, 0));
        let n = r.recording.frames[0].len().min(r.recording.frames[1].len()) as u64;
        // SAFETY: NULL or writable, as documented.
        unsafe {
            if let Some(p) = rows.as_mut() {
                *p = h as u32;
            }
            if let Some(p) = cols.as_mut() {
                *p = w as u32;
            }
            if let Some(p) = pairs.as_mut() {
                *p = n;
            }
            if let Some(p) = truncated.as_mut() {
                *p = u32::from(r.recording.truncated.is_some());
            }
        }
        Ok(())
    })
}

/// Copies a side's base image (its recorded base, or its first frame when
/// the file has none) into `rgb` (`len` bytes). Thread safety: one call at
/// a time per handle.
///
/// # Safety
/// `rgb` writable for `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_replay_base(
    replay: *mut tactile_replay,
    side: u32,
    rgb: *mut u8,
    len: usize,
) -> tactile_status {
    guard("tactile_replay_base", || {
        // SAFETY: a live handle, one call at a time.
        let r = unsafe { handle::get(Kind::Replay, replay, "replay") }?;
        let id = self::side(side)?;
        let base = r.recording.base(id).ok_or_else(|| {
            Failure::new(crate::status::TACTILE_ERR_INVALID_ARGUMENT, "no frames")
        })?;
        let src = base.image.as_bytes();
        if len != src.len() {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_SHAPE,
                format!("buffer has {len} bytes, an image has {}", src.len()),
            ));
        }
        // SAFETY: writable for `len` bytes as documented.
        unsafe { slice_mut(rgb, len, "rgb") }?.copy_from_slice(src);
        Ok(())
    })
}

/// The next pair (waiting as the pacing says) into `left` and `right`
/// (`len` bytes each); stamps into `left_info`/`right_info` (may be NULL).
/// At the end: `TACTILE_ERR_SENSOR` ("end of recording"). Thread safety:
/// one call at a time per handle.
///
/// # Safety
/// `left`/`right` writable for `len` bytes; infos NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_replay_read(
    replay: *mut tactile_replay,
    left: *mut u8,
    right: *mut u8,
    len: usize,
    left_info: *mut tactile_frame_info,
    right_info: *mut tactile_frame_info,
) -> tactile_status {
    guard("tactile_replay_read", || {
        // SAFETY: a live handle, one call at a time.
        let r = unsafe { handle::get(Kind::Replay, replay, "replay") }?;
        let want = r.frames[0].image.as_bytes().len();
        if len != want {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_SHAPE,
                format!("buffers have {len} bytes, an image has {want}"),
            ));
        }
        let [fl, fr] = &mut r.frames;
        r.left.read_into(fl)?;
        r.right.read_into(fr)?;
        for (frame, dst, info, what) in [
            (&*fl, left, left_info, "left"),
            (&*fr, right, right_info, "right"),
        ] {
            // SAFETY: writable for `len` bytes as documented.
            unsafe { slice_mut(dst, len, what) }?.copy_from_slice(frame.image.as_bytes());
            // SAFETY: NULL or writable as documented.
            if let Some(i) = unsafe { info.as_mut() } {
                *i = tactile_frame_info {
                    seq: frame.seq,
                    capture_ns: frame.capture_ns,
                    receive_ns: frame.receive_ns,
                };
            }
        }
        Ok(())
    })
}

/// Frees a replay; NULL or a dead handle is ignored. Thread safety: not
/// while another call uses the handle.
#[unsafe(no_mangle)]
pub extern "C" fn tactile_replay_free(replay: *mut tactile_replay) {
    let _ = guard("tactile_replay_free", || {
        drop(handle::release(Kind::Replay, replay));
        Ok(())
    });
}
