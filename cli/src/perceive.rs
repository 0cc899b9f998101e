//! The pipeline run once on a pair of sensors, for the commands that print
//! or draw the fields (`shear`, `fields`, `eval --out`).

use anyhow::{Context, Result};
use tactile::frame::{RgbImage, SensorId};
use tactile::perception::{Mode, Pipeline, PipelineConfig, Representation};

/// `[channel][row][col]` values.
pub type Nested = Vec<Vec<Vec<f32>>>;

/// Runs the pipeline once on `[(base, current); 2]` (left, right).
pub fn shear(pairs: &[(&RgbImage, &RgbImage); 2], mode: Mode) -> Result<(Nested, Nested)> {
    let (rows, cols) = pairs[0].0.size();
    let config = PipelineConfig {
        mode,
        representation: Representation::Hhd,
        image_rows: rows,
        image_cols: cols,
        parallel: true,
    };
    let mut pipeline = Pipeline::new(config).context("building the pipeline")?;
    pipeline.set_base(SensorId::Left, pairs[0].0)?;
    pipeline.set_base(SensorId::Right, pairs[1].0)?;
    pipeline.process(pairs[0].1, pairs[1].1)?;
    let hhd = pipeline
        .hhd()
        .context("the HHD representation has an HHD tensor")?;
    Ok((pipeline.shear_field().to_nested(), hhd.to_nested()))
}
