//! `tactile hhd FILE.json`: the natural HHD of one field.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use tactile::perception::hhd::{HhdParts, HhdScratch, NaturalHhd};

use crate::output::print_json;

/// Natural Helmholtz-Hodge decomposition of a 2-D vector field.
///
/// FILE holds one JSON object with `spacing` [dy, dx] and `field`
/// [y][x][2] (u along x, v along y); other keys are ignored, so a case of
/// the reference file works as is. Prints one JSON object with
/// `irrotational`, `solenoidal` and `harmonic` in the same indexing,
/// computed with the f64 operator.
#[derive(clap::Args)]
pub struct Args {
    /// The field, as JSON (`-` reads stdin).
    file: PathBuf,
}

#[derive(Deserialize)]
struct Input {
    spacing: [f64; 2],
    field: Vec<Vec<[f64; 2]>>,
}

type Field = Vec<Vec<[f64; 2]>>;

#[derive(Serialize)]
struct Output {
    irrotational: Field,
    solenoidal: Field,
    harmonic: Field,
}

pub fn run(args: &Args) -> Result<()> {
    let (name, text) = crate::output::read_input(&args.file)?;
    let input: Input = serde_json::from_str(&text).with_context(|| {
        format!("{name}: expected an object with `spacing` [dy, dx] and `field` [y][x][2]")
    })?;
    let rows = input.field.len();
    let cols = input.field.first().map_or(0, Vec::len);
    if let Some((y, row)) = input
        .field
        .iter()
        .enumerate()
        .find(|(_, r)| r.len() != cols)
    {
        bail!(
            "{name}: field row {y} has {} cells, row 0 has {cols}",
            row.len()
        );
    }
    let flat: Vec<f64> = input.field.iter().flatten().flatten().copied().collect();
    if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
        bail!(
            "{name}: field value at cell ({}, {}) is not finite",
            i / 2 / cols,
            i / 2 % cols
        );
    }
    let hhd = NaturalHhd::<f64>::new(rows, cols, input.spacing).with_context(|| name.clone())?;
    let mut parts = HhdParts::zeros(rows * cols);
    let mut scratch = HhdScratch::new(rows * cols);
    hhd.decompose(&flat, &mut parts, &mut scratch)?;
    let nest = |v: &[f64]| -> Field {
        v.chunks_exact(cols * 2)
            .map(|row| row.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
            .collect()
    };
    print_json(&Output {
        irrotational: nest(&parts.irrotational),
        solenoidal: nest(&parts.solenoidal),
        harmonic: nest(&parts.harmonic),
    })
}
