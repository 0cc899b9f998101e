//! The policy: load an ONNX model against a pipeline's configuration,
//! query its contract, infer.

use std::collections::HashMap;
use std::ffi::{CString, c_char};

use sdk::perception::PipelineConfig;
use sdk::perception::Tensor;
use sdk::policy::{OnnxOptions, OnnxPolicy, Policy, pipeline_for_model, read_metadata_props};

use crate::args::{options, out, slice, slice_mut, string};
use crate::handle::{self, Kind};
use crate::pipeline::{Declared, options_or_default, tactile_pipeline_options};
use crate::status::{Failure, FfiResult, guard, tactile_status};

/// How to run a model. Initialise with `tactile_policy_options_default`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct tactile_policy_options {
    /// `sizeof(tactile_policy_options)`, set by the _default function.
    pub struct_size: u32,
    /// Threads inside one operator. Default 1 (predictable latency).
    pub intra_threads: u32,
    /// Path of the ONNX Runtime library, or NULL to look in
    /// `ORT_DYLIB_PATH` and then the folder the setup script fills.
    pub library_path: *const c_char,
}

impl Default for tactile_policy_options {
    fn default() -> Self {
        tactile_policy_options {
            struct_size: std::mem::size_of::<Self>() as u32,
            intra_threads: 1,
            library_path: std::ptr::null(),
        }
    }
}

/// A loaded policy. Opaque.
pub struct tactile_policy {
    pub(crate) policy: OnnxPolicy,
    input: Tensor,
    metadata: HashMap<String, CString>,
}

impl tactile_policy {
    pub(crate) fn new(policy: OnnxPolicy) -> Self {
        let contract = policy.contract().clone();
        let metadata = contract
            .metadata
            .to_pairs()
            .into_iter()
            .filter_map(|(k, v)| Some((k, CString::new(v).ok()?)))
            .collect();
        tactile_policy {
            input: Tensor::zeros(contract.input_shape),
            policy,
            metadata,
        }
    }
}

/// Fills `options` with the defaults. Thread safety: any thread.
///
/// # Safety
/// `options` must be valid for writing one `tactile_policy_options`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_policy_options_default(
    options: *mut tactile_policy_options,
) -> tactile_status {
    guard("tactile_policy_options_default", || {
        // SAFETY: as the caller promises; NULL is refused.
        *unsafe { out(options, "options") }? = tactile_policy_options::default();
        Ok(())
    })
}

/// Loads the ONNX model at `path` and checks it against the contract and
/// against a pipeline built with `pipeline` (NULL: the defaults), whose
/// `TACTILE_MODE_FROM_MODEL` / `TACTILE_REPRESENTATION_FROM_MODEL` (the
/// defaults) take the model's own `tactile.preprocessing` /
/// `tactile.representation`; warms it up. Ask for the pipeline the model
/// runs with through `tactile_policy_metadata`. On failure `*out` is NULL
/// and the last error names the offending field (`TACTILE_ERR_MODEL`: an
/// explicit mode or representation the model was not trained for is one),
/// or says where the runtime was looked for (`TACTILE_ERR_RUNTIME`).
/// `options` may be NULL (defaults). Thread safety: any thread.
///
/// # Safety
/// `path` must be a NUL-terminated string; `pipeline` and `options` NULL
/// or valid options structs; `out` valid for writing a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_policy_load(
    path: *const c_char,
    pipeline: *const tactile_pipeline_options,
    options: *const tactile_policy_options,
    out_policy: *mut *mut tactile_policy,
) -> tactile_status {
    guard("tactile_policy_load", || {
        // SAFETY: as the caller promises; NULL is refused.
        let out_policy = unsafe { out(out_policy, "out") }?;
        *out_policy = std::ptr::null_mut();
        // SAFETY: NUL-terminated as documented.
        let path = unsafe { string(path, "path") }?;
        // SAFETY: NULL or a size-prefixed options struct.
        let pipeline = unsafe { options_or_default(pipeline) }?;
        let bytes = std::fs::read(path).map_err(|error| sdk::Error::Io {
            path: path.into(),
            error,
        })?;
        // What the model declares; a file that is not ONNX or lacks the
        // properties declares nothing, and the load below says why.
        let declared = pipeline_for_model(
            &read_metadata_props(&bytes).unwrap_or_default(),
            PipelineConfig::default(),
        );
        let config = pipeline.to_config(Declared {
            mode: declared.mode,
            representation: declared.representation,
        })?;
        let opts = if options.is_null() {
            tactile_policy_options::default()
        } else {
            // SAFETY: a size-prefixed options struct, as documented.
            unsafe { self::options(options, tactile_policy_options::default(), "policy options") }?
        };
        let library = if opts.library_path.is_null() {
            None
        } else {
            // SAFETY: NUL-terminated as documented.
            Some(unsafe { string(opts.library_path, "library_path") }?.into())
        };
        let onnx = OnnxOptions {
            library,
            intra_threads: opts.intra_threads as usize,
            // The load and warm-up limits keep their defaults.
            ..OnnxOptions::default()
        };
        let policy = OnnxPolicy::from_bytes(path, &bytes, &config, &onnx)?;
        *out_policy = handle::register(Kind::Policy, tactile_policy::new(policy))?;
        Ok(())
    })
}

/// Frees a policy. NULL, or a handle that is not live, is ignored. Do not
/// free a policy handed to `tactile_controller_new` (the controller owns it).
/// Thread safety: not while another call uses the handle.
#[unsafe(no_mangle)]
pub extern "C" fn tactile_policy_free(policy: *mut tactile_policy) {
    let _ = guard("tactile_policy_free", || {
        drop(handle::release(Kind::Policy, policy));
        Ok(())
    });
}

/// Writes the model's input `[channels, rows, cols]` to `shape` (three
/// `uint32_t`). Thread safety: one call at a time per handle.
///
/// # Safety
/// `shape` must be writable for three `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_policy_input_shape(
    policy: *const tactile_policy,
    shape: *mut u32,
) -> tactile_status {
    guard("tactile_policy_input_shape", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get_ref(Kind::Policy, policy, "policy") }?;
        // SAFETY: three writable u32 as documented.
        let shape = unsafe { slice_mut(shape, 3, "shape") }?;
        for (s, d) in shape.iter_mut().zip(p.policy.contract().input_shape) {
            *s = d as u32;
        }
        Ok(())
    })
}

/// Looks up a contract metadata property (`"tactile.representation"`,
/// `"tactile.grid"`, `"tactile.preprocessing"`, `"tactile.velocity_frame"`,
/// `"tactile.velocity_units"`, `"tactile.model_card"`). `*value` is owned by
/// the policy and valid until it is freed. Errors:
/// `TACTILE_ERR_INVALID_ARGUMENT` for another key. Thread safety: one call
/// at a time per handle.
///
/// # Safety
/// `key` must be a NUL-terminated string; `value` writable for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_policy_metadata(
    policy: *const tactile_policy,
    key: *const c_char,
    value: *mut *const c_char,
) -> tactile_status {
    guard("tactile_policy_metadata", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get_ref(Kind::Policy, policy, "policy") }?;
        // SAFETY: NUL-terminated as documented.
        let key = unsafe { string(key, "key") }?;
        // SAFETY: writable for a pointer as documented.
        let value = unsafe { out(value, "value") }?;
        let found = p.metadata.get(key).ok_or_else(|| {
            Failure::new(
                crate::status::TACTILE_ERR_INVALID_ARGUMENT,
                format!("no metadata key {key:?}"),
            )
        })?;
        *value = found.as_ptr();
        Ok(())
    })
}

/// One inference: `len` floats in the input layout (exactly the input's
/// size) to a tool-frame velocity in m/s, written to `velocity` (three
/// floats). Allocates nothing once warm. Errors: `TACTILE_ERR_SHAPE`;
/// `TACTILE_ERR_NON_FINITE` when the model answers NaN (never returned as
/// a velocity). Thread safety: one call at a time per handle.
///
/// # Safety
/// `tensor` readable for `len` floats; `velocity` writable for three.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn tactile_policy_infer(
    policy: *mut tactile_policy,
    tensor: *const f32,
    len: usize,
    velocity: *mut f32,
) -> tactile_status {
    guard("tactile_policy_infer", || {
        // SAFETY: a live handle, used from one thread at a time.
        let p = unsafe { handle::get(Kind::Policy, policy, "policy") }?;
        let need = p.input.as_slice().len();
        if len != need {
            return Err(Failure::new(
                crate::status::TACTILE_ERR_SHAPE,
                format!(
                    "tensor has {len} floats, the model takes {need} ({:?})",
                    p.input.shape()
                ),
            ));
        }
        // SAFETY: readable for `len` floats as documented.
        let src = unsafe { slice(tensor, len, "tensor") }?;
        // SAFETY: three writable floats as documented.
        let velocity = unsafe { slice_mut(velocity, 3, "velocity") }?;
        p.input.as_mut_slice().copy_from_slice(src);
        let v = p.policy.infer(&p.input)?;
        velocity.copy_from_slice(&v);
        Ok(())
    })
}

pub(crate) fn take(policy: *mut tactile_policy) -> FfiResult<Box<tactile_policy>> {
    if policy.is_null() {
        return Err(Failure::null("policy"));
    }
    handle::release(Kind::Policy, policy).ok_or_else(|| {
        Failure::new(
            crate::status::TACTILE_ERR_INVALID_HANDLE,
            "policy is not a live handle",
        )
    })
}
