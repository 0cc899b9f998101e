//! The one way in for a policy model: load it and derive the pipeline that
//! must feed it.
//!
//! A model declares what it takes (`tactile.representation`,
//! `tactile.grid`) and what it was trained on (`tactile.preprocessing`).
//! [`load`] builds the pipeline from that declaration, so a model fits by
//! default; a caller that needs something else (a camera pipeline that
//! runs `compat`, a tool that checks a model against a given pipeline)
//! says so in [`LoadOptions`], and a model that does not fit is then
//! refused naming the metadata key, as [`ModelContract::check`] does.
//!
//! ```no_run
//! use tactile::perception::Mode;
//! use tactile::policy::{LoadOptions, load};
//!
//! // The pipeline the model declares.
//! let loaded = load("models/hhd-sfe-pt.onnx", &LoadOptions::default())?;
//! assert_eq!(loaded.pipeline.mode, loaded.contract().preprocessing);
//! // A pipeline of the caller's: refused if the model was trained on another
//! // preprocessing (the error names `tactile.preprocessing`).
//! let strict = LoadOptions { mode: Some(Mode::Compat), ..LoadOptions::default() };
//! let _ = load("models/hhd-sfe-pt.onnx", &strict);
//! # Ok::<(), tactile::Error>(())
//! ```

use std::path::Path;

use super::Policy;
use super::contract::{ModelContract, pipeline_for_model};
use super::onnx::{OnnxOptions, OnnxPolicy, read_metadata_props};
use crate::error::{Error, Result};
use crate::perception::{Mode, PipelineConfig, Representation};

/// How [`load`] runs the model and builds its pipeline.
///
/// `Default`: ONNX Runtime's defaults ([`OnnxOptions::default`]), 320×427
/// GelSlim images, both sensors in parallel, and the mode and
/// representation the model declares.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadOptions {
    /// How ONNX Runtime runs the model.
    pub onnx: OnnxOptions,
    /// Rows of the sensor images the pipeline takes. A model trained on
    /// another image size (`tactile.image_size`; 320×427 when it has none)
    /// is refused naming that key.
    pub image_rows: usize,
    /// Columns of the sensor images the pipeline takes (as `image_rows`).
    pub image_cols: usize,
    /// [`PipelineConfig::parallel`].
    pub parallel: bool,
    /// The perception mode the pipeline must run. `None`: the model's
    /// `tactile.preprocessing`. Given and different from the model's, the
    /// load fails naming `tactile.preprocessing`.
    pub mode: Option<Mode>,
    /// The representation the pipeline must produce (for
    /// [`Representation::Tactile`], at exactly that size). `None`: the
    /// model's `tactile.representation` (and `tactile.grid` for TAC).
    /// Given and different, the load fails naming the key.
    pub representation: Option<Representation>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        let pipeline = PipelineConfig::default();
        LoadOptions {
            onnx: OnnxOptions::default(),
            image_rows: pipeline.image_rows,
            image_cols: pipeline.image_cols,
            parallel: pipeline.parallel,
            mode: None,
            representation: None,
        }
    }
}

impl LoadOptions {
    /// The pipeline to check a model with `metadata` against: the caller's
    /// choices where given, else what the model declares, else (for a
    /// model that declares nothing usable) the default pipeline's, which
    /// the contract check then refuses naming the key.
    pub fn pipeline_for(
        &self,
        metadata: &std::collections::HashMap<String, String>,
    ) -> PipelineConfig {
        let base = PipelineConfig {
            image_rows: self.image_rows,
            image_cols: self.image_cols,
            parallel: self.parallel,
            ..PipelineConfig::default()
        };
        let declared = pipeline_for_model(metadata, base);
        PipelineConfig {
            mode: self.mode.unwrap_or(declared.mode),
            representation: self.representation.unwrap_or(declared.representation),
            ..declared
        }
    }
}

/// A model loaded and checked, with the pipeline that feeds it.
pub struct LoadedPolicy {
    /// The policy, warmed up.
    pub policy: OnnxPolicy,
    /// The pipeline its contract was checked against: build the perception
    /// with exactly this.
    pub pipeline: PipelineConfig,
    /// The model's name in errors and reports (its path, as given).
    pub name: String,
}

impl LoadedPolicy {
    /// The contract the model was checked to fulfil.
    pub fn contract(&self) -> &ModelContract {
        self.policy.contract()
    }
}

impl std::fmt::Debug for LoadedPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedPolicy")
            .field("name", &self.name)
            .field("pipeline", &self.pipeline)
            .field("contract", self.policy.contract())
            .finish_non_exhaustive()
    }
}

/// Loads the model at `path`, derives its pipeline ([`LoadOptions`]),
/// checks the contract against it and warms the model up.
///
/// Errors: the file cannot be read ([`crate::ErrorKind::Io`]); it is not
/// an ONNX model, holds a non-finite number anywhere, breaks the contract,
/// was trained on another image size, or does not fit a mode or
/// representation the caller asked for ([`crate::ErrorKind::Model`],
/// naming the field); ONNX Runtime cannot be found or run, or loading or
/// the warm-up runs over its limit in [`OnnxOptions`]
/// ([`crate::ErrorKind::Runtime`]); the warm-up output is not finite.
pub fn load(path: impl AsRef<Path>, options: &LoadOptions) -> Result<LoadedPolicy> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|error| Error::Io {
        path: path.to_owned(),
        error,
    })?;
    load_bytes(&path.display().to_string(), &bytes, options)
}

/// As [`load`], from a model's bytes; `name` names it in errors.
pub fn load_bytes(name: &str, bytes: &[u8], options: &LoadOptions) -> Result<LoadedPolicy> {
    // Bytes that are not a model load against the default pipeline, and
    // the loader then says what is wrong with the file.
    let metadata = read_metadata_props(bytes).unwrap_or_default();
    let pipeline = options.pipeline_for(&metadata);
    let policy = OnnxPolicy::from_bytes(name, bytes, &pipeline, &options.onnx)?;
    Ok(LoadedPolicy {
        policy,
        pipeline,
        name: name.to_string(),
    })
}

impl ModelContract {
    /// The pipeline that feeds a model with this contract: the contract's
    /// representation and preprocessing on `base`'s image size and
    /// parallelism. For a policy loaded elsewhere (the C API's handles),
    /// so that it and [`load`] derive the pipeline alike.
    pub fn pipeline(&self, base: PipelineConfig) -> PipelineConfig {
        PipelineConfig {
            mode: self.preprocessing,
            representation: self.representation,
            ..base
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ErrorKind;
    use crate::policy::{ModelMetadata, mlp_model};

    fn model(config: &PipelineConfig) -> Vec<u8> {
        let shape = config.tensor_shape();
        let n: usize = shape.iter().product();
        let card = serde_json::json!({"architecture": "load test"});
        let meta = ModelMetadata::for_pipeline(config, &card);
        mlp_model(shape, &meta, &[(vec![0.001; 3 * n], vec![0.0; 3])])
    }

    fn fast_sf() -> PipelineConfig {
        PipelineConfig {
            mode: Mode::Fast,
            representation: Representation::ShearField,
            ..PipelineConfig::default()
        }
    }

    #[test]
    fn by_default_the_pipeline_is_the_one_the_model_declares() {
        let loaded = load_bytes("fast-sf", &model(&fast_sf()), &LoadOptions::default()).unwrap();
        assert_eq!(loaded.pipeline, fast_sf());
        assert_eq!(loaded.name, "fast-sf");
        assert_eq!(loaded.contract().preprocessing, Mode::Fast);
        assert_eq!(loaded.contract().input_shape, [4, 13, 18]);
        // The contract derives the same pipeline.
        assert_eq!(
            loaded.contract().pipeline(PipelineConfig::default()),
            loaded.pipeline
        );
    }

    #[test]
    fn a_tac_model_gets_a_pipeline_of_its_own_image_size() {
        let tac = PipelineConfig {
            representation: Representation::Tactile { rows: 20, cols: 30 },
            ..PipelineConfig::default()
        };
        let loaded = load_bytes("tac", &model(&tac), &LoadOptions::default()).unwrap();
        assert_eq!(loaded.pipeline, tac);
        assert_eq!(loaded.contract().input_shape, [6, 20, 30]);
    }

    #[test]
    fn an_explicit_choice_that_agrees_changes_nothing() {
        let options = LoadOptions {
            mode: Some(Mode::Fast),
            representation: Some(Representation::ShearField),
            ..LoadOptions::default()
        };
        let loaded = load_bytes("fast-sf", &model(&fast_sf()), &options).unwrap();
        assert_eq!(loaded.pipeline, fast_sf());
    }

    #[test]
    fn a_mismatch_is_refused_only_when_the_caller_asked_for_it() {
        let bytes = model(&fast_sf());
        let field = |options: &LoadOptions| match load_bytes("m", &bytes, options) {
            Err(Error::Model { field, reason, .. }) => (field, reason),
            other => panic!("expected a model error, got {other:?}"),
        };
        let (key, reason) = field(&LoadOptions {
            mode: Some(Mode::Compat),
            ..LoadOptions::default()
        });
        assert_eq!(key, "tactile.preprocessing");
        assert!(
            reason.contains("\"fast\"") && reason.contains("\"compat\""),
            "{reason}"
        );
        let (key, _) = field(&LoadOptions {
            representation: Some(Representation::Hhd),
            ..LoadOptions::default()
        });
        assert_eq!(key, "tactile.representation");
    }

    #[test]
    fn the_image_size_and_parallelism_are_the_callers() {
        let options = LoadOptions {
            image_rows: 160,
            image_cols: 214,
            parallel: false,
            ..LoadOptions::default()
        };
        let small = PipelineConfig {
            image_rows: 160,
            image_cols: 214,
            parallel: false,
            ..fast_sf()
        };
        let loaded = load_bytes("small", &model(&small), &options).unwrap();
        assert_eq!(loaded.pipeline, small);
        assert_eq!(loaded.contract().input_shape, [4, 7, 9]);
    }

    #[test]
    fn files_that_are_missing_or_not_models_are_typed_errors() {
        let missing = load("/nonexistent/model.onnx", &LoadOptions::default()).unwrap_err();
        assert_eq!(missing.kind(), ErrorKind::Io);
        assert!(missing.to_string().contains("/nonexistent/model.onnx"));
        let junk =
            load_bytes("junk", b"not a model \xff\xff", &LoadOptions::default()).unwrap_err();
        assert_eq!(junk.kind(), ErrorKind::Model);
        assert!(junk.to_string().contains("not an ONNX model"), "{junk}");
    }
}
