//! The policy model contract (docs/src/model-contract.md), checked field by field.

use std::collections::HashMap;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::perception::{Mode, PipelineConfig, Representation};

/// Name of the model's one input.
pub const INPUT_NAME: &str = "tactile";
/// Name of the model's one output.
pub const OUTPUT_NAME: &str = "velocity";

/// The metadata key of the sensor image size a model was trained on,
/// `ROWSxCOLS` (`320x427`). Not among [`metadata_keys`]: a model that does
/// not carry it (every model written before it existed) is taken to have
/// been trained on [`UNDECLARED_IMAGE_SIZE`].
pub const IMAGE_SIZE_KEY: &str = "tactile.image_size";

/// The image size, `(rows, cols)`, of a model that does not declare
/// [`IMAGE_SIZE_KEY`]: the GelSlim 4.0 image, the only size the contract
/// named before the key existed.
pub const UNDECLARED_IMAGE_SIZE: (usize, usize) = (320, 427);

/// The metadata keys every model must carry.
pub fn metadata_keys() -> [&'static str; 6] {
    [
        "tactile.representation",
        "tactile.grid",
        "tactile.preprocessing",
        "tactile.velocity_frame",
        "tactile.velocity_units",
        "tactile.model_card",
    ]
}

/// The metadata a conforming model carries, as strings.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ModelMetadata {
    /// `hhd`, `sf` or `tac`.
    pub representation: String,
    /// `13x18`, or the TAC image size `HxW`.
    pub grid: String,
    /// The perception mode it was trained on (`compat`, `fast`).
    pub preprocessing: String,
    /// Always `tool`.
    pub velocity_frame: String,
    /// Always `m/s`.
    pub velocity_units: String,
    /// JSON: architecture, training data, seed, metrics.
    pub model_card: String,
    /// The sensor image size it was trained on, `ROWSxCOLS`
    /// ([`IMAGE_SIZE_KEY`]); `None` when the model does not say.
    pub image_size: Option<String>,
}

impl ModelMetadata {
    /// The metadata of a model fed by a pipeline with `config`.
    pub fn for_pipeline(config: &PipelineConfig, model_card: &serde_json::Value) -> Self {
        let (rows, cols) = match config.representation {
            Representation::Tactile { rows, cols } => (rows, cols),
            _ => config.grid_size(),
        };
        ModelMetadata {
            representation: config.representation.name().to_string(),
            grid: format!("{rows}x{cols}"),
            preprocessing: config.mode.name().to_string(),
            velocity_frame: "tool".into(),
            velocity_units: "m/s".into(),
            model_card: model_card.to_string(),
            image_size: Some(format!("{}x{}", config.image_rows, config.image_cols)),
        }
    }

    /// `(key, value)` pairs in the order of [`metadata_keys`], then
    /// [`IMAGE_SIZE_KEY`] if present.
    pub fn to_pairs(&self) -> Vec<(String, String)> {
        let values = [
            &self.representation,
            &self.grid,
            &self.preprocessing,
            &self.velocity_frame,
            &self.velocity_units,
            &self.model_card,
        ];
        metadata_keys()
            .iter()
            .zip(values)
            .map(|(k, v)| (k.to_string(), v.clone()))
            .chain(
                self.image_size
                    .iter()
                    .map(|v| (IMAGE_SIZE_KEY.to_string(), v.clone())),
            )
            .collect()
    }
}

/// What a loaded model was checked to be.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelContract {
    /// The representation it takes.
    #[serde(serialize_with = "ser_representation")]
    pub representation: Representation,
    /// The perception mode it was trained on.
    #[serde(serialize_with = "ser_mode")]
    pub preprocessing: Mode,
    /// `[C, H, W]` of one input tensor.
    pub input_shape: [usize; 3],
    /// The sensor image size `[rows, cols]` it was trained on: its
    /// [`IMAGE_SIZE_KEY`], or [`UNDECLARED_IMAGE_SIZE`] when it has none
    /// (`metadata.image_size` says which).
    pub image_size: [usize; 2],
    /// The raw metadata.
    pub metadata: ModelMetadata,
    /// The model card, parsed.
    pub model_card: serde_json::Value,
}

fn ser_representation<S: serde::Serializer>(
    r: &Representation,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(r.name())
}

fn ser_mode<S: serde::Serializer>(m: &Mode, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(m.name())
}

/// One input or output as the runtime reports it: name, element type is
/// f32, and dims (`-1` for a dynamic one).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Port {
    /// Its name.
    pub name: String,
    /// Whether its elements are f32.
    pub is_f32: bool,
    /// Its dims, `-1` where dynamic.
    pub dims: Vec<i64>,
}

impl ModelContract {
    /// Checks a model's ports and metadata against the contract and against
    /// the pipeline that will feed it. `model` names the model in errors.
    pub fn check(
        model: &str,
        inputs: &[Port],
        outputs: &[Port],
        metadata: &HashMap<String, String>,
        pipeline: &PipelineConfig,
    ) -> Result<Self> {
        let refuse = |field: &str, reason: String| Error::Model {
            model: model.to_string(),
            field: field.to_string(),
            reason,
        };
        // Metadata first: the shapes are judged against what it declares.
        let get = |key: &str| -> Result<String> {
            metadata
                .get(key)
                .cloned()
                .ok_or_else(|| refuse(key, "required metadata property is missing".into()))
        };
        let meta = ModelMetadata {
            representation: get("tactile.representation")?,
            grid: get("tactile.grid")?,
            preprocessing: get("tactile.preprocessing")?,
            velocity_frame: get("tactile.velocity_frame")?,
            velocity_units: get("tactile.velocity_units")?,
            model_card: get("tactile.model_card")?,
            image_size: metadata.get(IMAGE_SIZE_KEY).cloned(),
        };
        let (gh, gw) = parse_grid(&meta.grid)
            .ok_or_else(|| refuse("tactile.grid", format!("{:?} is not HxW", meta.grid)))?;
        let trained_on = match &meta.image_size {
            Some(size) => parse_grid(size).ok_or_else(|| {
                refuse(
                    IMAGE_SIZE_KEY,
                    format!("{size:?} is not ROWSxCOLS (for example \"320x427\")"),
                )
            })?,
            None => UNDECLARED_IMAGE_SIZE,
        };
        let representation = match meta.representation.as_str() {
            "hhd" => Representation::Hhd,
            "sf" => Representation::ShearField,
            "tac" => Representation::Tactile { rows: gh, cols: gw },
            other => {
                return Err(refuse(
                    "tactile.representation",
                    format!("{other:?} (expected hhd, sf or tac)"),
                ));
            }
        };
        if meta.velocity_frame != "tool" {
            return Err(refuse(
                "tactile.velocity_frame",
                format!(
                    "{:?} (the runtime takes velocities in the tool frame: \"tool\")",
                    meta.velocity_frame
                ),
            ));
        }
        if meta.velocity_units != "m/s" {
            return Err(refuse(
                "tactile.velocity_units",
                format!("{:?} (expected \"m/s\")", meta.velocity_units),
            ));
        }
        let model_card: serde_json::Value = serde_json::from_str(&meta.model_card)
            .map_err(|e| refuse("tactile.model_card", format!("not JSON: {e}")))?;
        let preprocessing: Mode = meta.preprocessing.parse().map_err(|_| {
            refuse(
                "tactile.preprocessing",
                format!(
                    "{:?} is not a perception mode of this SDK (compat, fast)",
                    meta.preprocessing
                ),
            )
        })?;

        // Against the pipeline.
        if representation.name() != pipeline.representation.name() {
            return Err(refuse(
                "tactile.representation",
                format!(
                    "the model takes {:?} but the pipeline produces {:?}",
                    representation.name(),
                    pipeline.representation.name()
                ),
            ));
        }
        let sensors = (pipeline.image_rows, pipeline.image_cols);
        if trained_on != sensors {
            let declared = match meta.image_size {
                Some(_) => "was trained on",
                None => "does not declare its image size and is taken to be trained on",
            };
            return Err(refuse(
                IMAGE_SIZE_KEY,
                format!(
                    "the model {declared} {}x{} images but the pipeline takes {}x{}",
                    trained_on.0, trained_on.1, sensors.0, sensors.1
                ),
            ));
        }
        let expected_shape = pipeline.tensor_shape();
        let want_grid = (expected_shape[1], expected_shape[2]);
        if (gh, gw) != want_grid {
            return Err(refuse(
                "tactile.grid",
                format!(
                    "{}x{} but the pipeline produces {}x{}",
                    gh, gw, want_grid.0, want_grid.1
                ),
            ));
        }
        if preprocessing != pipeline.mode {
            return Err(refuse(
                "tactile.preprocessing",
                format!(
                    "the model was trained on {:?} preprocessing but the pipeline runs {:?}",
                    preprocessing.name(),
                    pipeline.mode.name()
                ),
            ));
        }

        // Ports.
        let [input] = inputs else {
            return Err(refuse(
                "inputs",
                format!(
                    "{} inputs, the contract has one ({INPUT_NAME:?})",
                    inputs.len()
                ),
            ));
        };
        let [output] = outputs else {
            return Err(refuse(
                "outputs",
                format!(
                    "{} outputs, the contract has one ({OUTPUT_NAME:?})",
                    outputs.len()
                ),
            ));
        };
        if input.name != INPUT_NAME {
            return Err(refuse(
                "input name",
                format!("{:?} (expected {INPUT_NAME:?})", input.name),
            ));
        }
        if output.name != OUTPUT_NAME {
            return Err(refuse(
                "output name",
                format!("{:?} (expected {OUTPUT_NAME:?})", output.name),
            ));
        }
        if !input.is_f32 || !output.is_f32 {
            return Err(refuse(
                "element type",
                "input and output must be float32".into(),
            ));
        }
        let want_in: Vec<i64> = expected_shape.iter().map(|&d| d as i64).collect();
        if input.dims.len() != 4 || input.dims[1..] != want_in[..] {
            return Err(refuse(
                "input shape",
                format!(
                    "{} {:?}, expected [N, {}, {}, {}] with N dynamic",
                    INPUT_NAME, input.dims, want_in[0], want_in[1], want_in[2]
                ),
            ));
        }
        if input.dims[0] != -1 {
            return Err(refuse(
                "input shape",
                format!(
                    "batch dimension is fixed at {}, must be dynamic",
                    input.dims[0]
                ),
            ));
        }
        if output.dims.len() != 2 || output.dims[1] != 3 || output.dims[0] != -1 {
            return Err(refuse(
                "output shape",
                format!(
                    "{} {:?}, expected [N, 3] with N dynamic",
                    OUTPUT_NAME, output.dims
                ),
            ));
        }
        Ok(ModelContract {
            representation,
            preprocessing,
            input_shape: expected_shape,
            image_size: [trained_on.0, trained_on.1],
            metadata: meta,
            model_card,
        })
    }

    /// Values in one input tensor.
    pub fn input_len(&self) -> usize {
        self.input_shape.iter().product()
    }
}

fn parse_grid(s: &str) -> Option<(usize, usize)> {
    let (h, w) = s.split_once('x')?;
    let (h, w) = (h.parse().ok()?, w.parse().ok()?);
    (h > 0 && w > 0).then_some((h, w))
}

/// The pipeline a model asks for, from its metadata properties
/// (`tactile.representation`, `tactile.grid`, `tactile.preprocessing`), on
/// top of `base` (image size, parallelism). Missing or unknown values keep
/// `base`'s: loading the model against the result then names them.
pub fn pipeline_for_model(
    metadata: &HashMap<String, String>,
    base: PipelineConfig,
) -> PipelineConfig {
    let get = |k: &str| metadata.get(k).map(String::as_str);
    let representation = match get("tactile.representation") {
        Some("hhd") => Representation::Hhd,
        Some("sf") => Representation::ShearField,
        Some("tac") => match get("tactile.grid").and_then(parse_grid) {
            Some((rows, cols)) => Representation::Tactile { rows, cols },
            None => base.representation,
        },
        _ => base.representation,
    };
    let mode = get("tactile.preprocessing")
        .and_then(|m| m.parse().ok())
        .unwrap_or(base.mode);
    PipelineConfig {
        representation,
        mode,
        ..base
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pipeline_follows_the_model_metadata() {
        let meta = |pairs: &[(&str, &str)]| {
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect()
        };
        let base = PipelineConfig::default();
        let p = pipeline_for_model(
            &meta(&[
                ("tactile.representation", "sf"),
                ("tactile.preprocessing", "fast"),
            ]),
            base,
        );
        assert_eq!(
            (p.representation, p.mode),
            (Representation::ShearField, Mode::Fast)
        );
        let p = pipeline_for_model(
            &meta(&[
                ("tactile.representation", "tac"),
                ("tactile.grid", "80x107"),
            ]),
            base,
        );
        assert_eq!(
            p.representation,
            Representation::Tactile {
                rows: 80,
                cols: 107
            }
        );
        let p = pipeline_for_model(
            &meta(&[
                ("tactile.representation", "voxels"),
                ("tactile.preprocessing", "gpu"),
            ]),
            base,
        );
        assert_eq!(
            p, base,
            "unknown values keep the base; loading then names them"
        );
    }
}
