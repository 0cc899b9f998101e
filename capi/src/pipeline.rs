//! The perception pipeline: images in, tensors in the contract layouts out.

use sdk::frame::{RgbImage, SensorId};
use sdk::perception::{Mode, Pipeline, PipelineConfig, Representation};

use crate::args::{options, slice, slice_mut};
use crate::handle::{self, Kind};
use crate::status::{Failure, FfiResult, guard, tactile_status};

/// `tactile_pipeline_options.mode`: as the model declares (its
/// `tactile.preprocessing`), the default. Where there is no model
/// (`tactile_pipeline_new`, or `tactile_sim_run` with the reference policy)
/// it means compat.
///
/// Why the numbers are not in order: 0.1 had compat = 0 and fast = 1. A
/// program built against that header keeps its meaning here: its fast is
/// still fast, and its compat (0) is now "as the model declares", which is
/// compat wherever there is no model and differs only where 0.1 refused
/// the model (trained on fast, loaded for compat).
pub const TACTILE_MODE_FROM_MODEL: u32 = 0;
/// `tactile_pipeline_options.mode`: flow at half resolution.
pub const TACTILE_MODE_FAST: u32 = 1;
/// `tactile_pipeline_options.mode`: the reference pipeline.
pub const TACTILE_MODE_COMPAT: u32 = 2;
/// `tactile_pipeline_options.representation`: as the model declares (its
/// `tactile.representation`, and for TAC its `tactile.grid` as
/// `tac_rows`x`tac_cols`), the default. Without a model it means HHD. The
/// numbering keeps 0.1's sf and tac values, as for the modes.
pub const TACTILE_REPRESENTATION_FROM_MODEL: u32 = 0;
/// `tactile_pipeline_options.representation`: shear field, `[4, 13, 18]`.
pub const TACTILE_REPRESENTATION_SF: u32 = 1;
/// `tactile_pipeline_options.representation`: both images, `[6, tac_rows, tac_cols]`.
pub const TACTILE_REPRESENTATION_TAC: u32 = 2;
/// `tactile_pipeline_options.representation`: natural HHD, `[8, 13, 18]`.
pub const TACTILE_REPRESENTATION_HHD: u32 = 3;
/// The left sensor.
pub const TACTILE_SIDE_LEFT: u32 = 0;
/// The right sensor.
pub const TACTILE_SIDE_RIGHT: u32 = 1;

/// How to build a pipeline. Initialise with
/// `tactile_pipeline_options_default`, then change fields.
///
/// Left at their defaults, `mode` and `representation` take what the model
/// declares when the options go with one (`tactile_policy_load`,
/// `tactile_controller_new`), so the shipped models load as they are; a
/// value set explicitly is checked against the model instead, and a
/// mismatch is `TACTILE_ERR_MODEL` naming the metadata field.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct tactile_pipeline_options {
    /// `sizeof(tactile_pipeline_options)`, set by the _default function.
    pub struct_size: u32,
    /// `TACTILE_MODE_*`. Default `TACTILE_MODE_FROM_MODEL` (compat
    /// without a model).
    pub mode: u32,
    /// `TACTILE_REPRESENTATION_*`. Default
    /// `TACTILE_REPRESENTATION_FROM_MODEL` (HHD without a model).
    pub representation: u32,
    /// Image rows. Default 320 (GelSlim 4.0).
    pub image_rows: u32,
    /// Image columns. Default 427.
    pub image_cols: u32,
    /// TAC only: rows of the resized images. Default 80 (a TAC
    /// representation taken from the model takes the model's grid).
    pub tac_rows: u32,
    /// TAC only: columns of the resized images. Default 107.
    pub tac_cols: u32,
    /// Non-zero: process the two sensors in parallel (one worker thread
    /// owned by the pipeline). Default 1.
    pub parallel: u32,
}

impl Default for tactile_pipeline_options {
    fn default() -> Self {
        tactile_pipeline_options {
            struct_size: std::mem::size_of::<Self>() as u32,
            mode: TACTILE_MODE_FROM_MODEL,
            representation: TACTILE_REPRESENTATION_FROM_MODEL,
            image_rows: 320,
            image_cols: 427,
            tac_rows: 80,
            tac_cols: 107,
            parallel: 1,
        }
    }
}

/// What a model declares about its pipeline: what the `FROM_MODEL` values
/// of [`tactile_pipeline_options`] stand for.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Declared {
    pub(crate) mode: Mode,
    pub(crate) representation: Representation,
}

impl Declared {
    /// Where there is no model: compat, HHD.
    pub(crate) const NO_MODEL: Declared = Declared {
        mode: Mode::Compat,
        representation: Representation::Hhd,
    };

    /// A loaded model's contract.
    pub(crate) fn of(contract: &sdk::policy::ModelContract) -> Declared {
        Declared {
            mode: contract.preprocessing,
            representation: contract.representation,
        }
    }
}

impl tactile_pipeline_options {
    /// The pipeline these options ask for, the `FROM_MODEL` fields taking
    /// `declared`'s values.
    pub(crate) fn to_config(self, declared: Declared) -> FfiResult<PipelineConfig> {
        let invalid = |m: String| Failure::new(crate::status::TACTILE_ERR_INVALID_ARGUMENT, m);
        let mode = match self.mode {
            TACTILE_MODE_FROM_MODEL => declared.mode,
            TACTILE_MODE_COMPAT => Mode::Compat,
            TACTILE_MODE_FAST => Mode::Fast,
            m => return Err(invalid(format!("mode {m} is not a TACTILE_MODE_*"))),
        };
        let representation = match self.representation {
            TACTILE_REPRESENTATION_FROM_MODEL => declared.representation,
            TACTILE_REPRESENTATION_HHD => Representation::Hhd,
            TACTILE_REPRESENTATION_SF => Representation::ShearField,
            TACTILE_REPRESENTATION_TAC => Representation::Tactile {
                rows: self.tac_rows as usize,
                cols: self.tac_cols as usize,
            },
            r => {
                return Err(invalid(format!(
                    "representation {r} is not a TACTILE_REPRESENTATION_*"
                )));
            }
        };
        Ok(PipelineConfig {
            mode,
            representation,
            image_rows: self.image_rows as usize,
            image_cols: self.image_cols as usize,
            parallel: self.parallel != 0,
        })
    }
}

pub(crate) fn side(side: u32) -> FfiResult<SensorId> {
    match side {
        TACTILE_SIDE_LEFT => Ok(SensorId::Left),
        TACTILE_SIDE_RIGHT => Ok(SensorId::Right),
        s => Err(Failure::new(
            crate::status::TACTILE_ERR_INVALID_ARGUMENT,
            format!("side {s} is not TACTILE_SIDE_LEFT or TACTILE_SIDE_RIGHT"),
        )),
    }
}

/// Copies `len` bytes of RGB into `image`, checking the length.
///
/// # Safety
/// `rgb` must be readable for `len` bytes.
pub(crate) unsafe fn load_image(
    image: &mut RgbImage,
    rgb: *const u8,
    len: usize,
    what: &str,
) -> FfiResult {
    let want = image.as_bytes().len();
    if len != want {
        return Err(Failure::new(
            crate::status::TACTILE_ERR_SHAPE,
            format!(
                "{what} has {len} bytes, expected {want} ({}x{}x3 RGB)",
                image.rows(),
                image.cols()
            ),
        ));
    }
    // SAFETY: readable for `len` bytes as the caller promises.
    let src = unsafe { slice(rgb, len, what) }?;
    image.as_bytes_mut().copy_from_slice(src);
    Ok(())
}

/// A pipeline. Opaque.
pub struct tactile_pipeline {
    pipeline: Pipeline,
    left: RgbImage,
    right: RgbImage,
}

/// Fills `options` with the defaults (mode and representation as the
/// model declares, compat and HHD without one; 320x427, parallel) and its
/// `struct_size`. Thread safety: any thread.
///
/// # Safety
/// `options` must be valid for writing one `tactile_pipeline_options`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_pipeline_options_default(
    options: *mut tactile_pipeline_options,
) -> tactile_status {
    guard("tactile_pipeline_options_default", || {
        // SAFETY: as the caller promises; NULL is refused.
        *unsafe { crate::args::out(options, "options") }? = tactile_pipeline_options::default();
        Ok(())
    })
}

/// Builds a pipeline and all its buffers; `FROM_MODEL` (there is no model
/// here) means compat and HHD. On success `*out` is a new handle
/// for `tactile_pipeline_free`; on failure `*out` is set to NULL.
/// Thread safety: any thread.
///
/// # Safety
/// `options` must be a valid options struct (see its `struct_size`); `out`
/// must be valid for writing a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_pipeline_new(
    options: *const tactile_pipeline_options,
    out: *mut *mut tactile_pipeline,
) -> tactile_status {
    guard("tactile_pipeline_new", || {
        // SAFETY: as the caller promises; NULL is refused.
        let out = unsafe { crate::args::out(out, "out") }?;
        *out = std::ptr::null_mut();
        // SAFETY: a size-prefixed options struct, as documented.
        let opts = unsafe { options_or_default(options) }?;
        let config = opts.to_config(Declared::NO_MODEL)?;
        let pipeline = Pipeline::new(config)?;
        let (rows, cols) = (config.image_rows, config.image_cols);
        *out = handle::register(
            Kind::Pipeline,
            tactile_pipeline {
                pipeline,
                left: RgbImage::new(rows, cols),
                right: RgbImage::new(rows, cols),
            },
        )?;
        Ok(())
    })
}

/// NULL means the defaults.
///
/// # Safety
/// As [`options`].
pub(crate) unsafe fn options_or_default(
    ptr: *const tactile_pipeline_options,
) -> FfiResult<tactile_pipeline_options> {
    if ptr.is_null() {
        return Ok(tactile_pipeline_options::default());
    }
    // SAFETY: as the caller promises.
    unsafe { options(ptr, tactile_pipeline_options::default(), "pipeline options") }
}

/// Frees a pipeline (and joins its worker thread). NULL, or a handle that
/// is not live, is ignored. Thread safety: not while another call uses the
/// handle.
#[unsafe(no_mangle)]
pub extern "C" fn tactile_pipeline_free(pipeline: *mut tactile_pipeline) {
    let _ = guard("tactile_pipeline_free", || {
        drop(handle::release(Kind::Pipeline, pipeline));
        Ok(())
    });
}

/// Writes the output tensor's `[channels, rows, cols]` to `shape` (three
/// `uint32_t`). Thread safety: one call at a time per handle.
///
/// # Safety
/// `shape` must be valid for writing three `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_pipeline_tensor_shape(
    pipeline: *const tactile_pipeline,
    shape: *mut u32,
) -> tactile_status {
    guard("tactile_pipeline_tensor_shape", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get_ref(Kind::Pipeline, pipeline, "pipeline") }?;
        // SAFETY: three writable u32 as documented.
        let shape = unsafe { slice_mut(shape, 3, "shape") }?;
        for (s, d) in shape.iter_mut().zip(p.pipeline.config().tensor_shape()) {
            *s = d as u32;
        }
        Ok(())
    })
}

/// Sets (or replaces: re-tare) one sensor's base image: `len` bytes of
/// 8-bit RGB, row-major, `image_rows x image_cols`. `side` is
/// `TACTILE_SIDE_*`. Errors: `TACTILE_ERR_SHAPE` for a wrong length.
/// Thread safety: one call at a time per handle.
///
/// # Safety
/// `rgb` must be readable for `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_pipeline_set_base(
    pipeline: *mut tactile_pipeline,
    side: u32,
    rgb: *const u8,
    len: usize,
) -> tactile_status {
    guard("tactile_pipeline_set_base", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get(Kind::Pipeline, pipeline, "pipeline") }?;
        let id = self::side(side)?;
        // SAFETY: readable for `len` bytes as documented.
        unsafe { load_image(&mut p.left, rgb, len, "base image") }?;
        p.pipeline.set_base(id, &p.left)?;
        Ok(())
    })
}

/// Processes one synchronised pair (`image_len` bytes of RGB each) into
/// `out`, `out_len` floats in the layout of the representation (see
/// `tactile_pipeline_tensor_shape`). Allocates nothing. Errors:
/// `TACTILE_ERR_SHAPE` for a wrong image length or an `out` shorter than
/// the tensor; `TACTILE_ERR_NOT_TARED` before both bases are set.
/// Thread safety: one call at a time per handle.
///
/// # Safety
/// `left` and `right` must be readable for `image_len` bytes; `out` must be
/// writable for `out_len` floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_pipeline_process(
    pipeline: *mut tactile_pipeline,
    left: *const u8,
    right: *const u8,
    image_len: usize,
    out: *mut f32,
    out_len: usize,
) -> tactile_status {
    guard("tactile_pipeline_process", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get(Kind::Pipeline, pipeline, "pipeline") }?;
        // SAFETY: readable for `image_len` bytes as documented.
        unsafe { load_image(&mut p.left, left, image_len, "left image") }?;
        // SAFETY: as above.
        unsafe { load_image(&mut p.right, right, image_len, "right image") }?;
        let need: usize = p.pipeline.config().tensor_shape().iter().product();
        if out_len < need {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_SHAPE,
                format!("output buffer holds {out_len} floats, the tensor needs {need}"),
            ));
        }
        // SAFETY: writable for `out_len` >= `need` floats as documented.
        let out = unsafe { slice_mut(out, need, "out") }?;
        let tensor = p.pipeline.process(&p.left, &p.right)?;
        out.copy_from_slice(tensor.as_slice());
        Ok(())
    })
}

/// Copies the last tick's shear field (`[4, rows, cols]`, SF and HHD
/// representations) into `out` (`out_len` floats, at least the field's
/// size). Thread safety: one call at a time per handle.
///
/// # Safety
/// `out` must be writable for `out_len` floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_pipeline_shear_field(
    pipeline: *const tactile_pipeline,
    out: *mut f32,
    out_len: usize,
) -> tactile_status {
    guard("tactile_pipeline_shear_field", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get_ref(Kind::Pipeline, pipeline, "pipeline") }?;
        let field = p.pipeline.shear_field().as_slice();
        if out_len < field.len() {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_SHAPE,
                format!(
                    "output buffer holds {out_len} floats, the shear field needs {}",
                    field.len()
                ),
            ));
        }
        // SAFETY: writable for `out_len` floats as documented.
        unsafe { slice_mut(out, field.len(), "out") }?.copy_from_slice(field);
        Ok(())
    })
}
