//! `tactile fields`: the pipeline on the bundled sample pair, drawn as a picture.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use tactile::image_io::read_sample_pairs;
use tactile::perception::Mode;

use crate::output::print_text;
use crate::perceive::shear;
use crate::plot::{draw_fields, max_norm, register_font};

/// Runs the pipeline on a sample pair and writes a picture of the fields:
/// per sensor the current image with the shear field, its irrotational
/// part (pressing, divergence) and its solenoidal part (twisting, curl).
#[derive(clap::Args)]
pub struct Args {
    /// Folder of sample pairs (`<name>_{left,right}_{base,current}.png`);
    /// default: the reference pairs bundled with the repository.
    #[arg(long, value_name = "DIR")]
    pairs: Option<PathBuf>,
    /// Which pair to draw (its name prefix); default: the first.
    #[arg(long)]
    pair: Option<String>,
    /// Perception mode.
    #[arg(long, default_value = "compat")]
    mode: Mode,
    /// Where to write the picture.
    #[arg(long, short, default_value = "out/fields.png")]
    out: PathBuf,
}

/// The bundled pairs, found from the source tree (the demo runs from a
/// checkout, through `make demo`).
fn bundled_pairs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/reference/pipeline")
}

pub fn run(args: &Args) -> Result<()> {
    let dir = args.pairs.clone().unwrap_or_else(bundled_pairs);
    let pairs = read_sample_pairs(&dir)?;
    let pair = match &args.pair {
        None => &pairs[0],
        Some(name) => pairs.iter().find(|p| &p.name == name).with_context(|| {
            let names: Vec<&str> = pairs.iter().map(|p| p.name.as_str()).collect();
            format!(
                "no pair {name:?} in {} (have {})",
                dir.display(),
                names.join(", ")
            )
        })?,
    };
    let (sf, hhd) = shear(
        &[(&pair.left.0, &pair.left.1), (&pair.right.0, &pair.right.1)],
        args.mode,
    )?;
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let fonts = register_font();
    draw_fields(&args.out, [&pair.left.1, &pair.right.1], &sf, &hhd, fonts)
        .with_context(|| format!("drawing {}", args.out.display()))?;
    let mut summary = format!(
        "pair {} ({} mode): {}x{} images -> {}x{} grid per sensor\n",
        pair.name,
        args.mode,
        pair.left.0.rows(),
        pair.left.0.cols(),
        sf[0].len(),
        sf[0][0].len()
    );
    for (s, side) in ["left", "right"].iter().enumerate() {
        let mean = |c: usize| mean_of(&sf[2 * s + c]);
        summary += &format!(
            "  {side:5} mean shear ({:+.3}, {:+.3}) px, max |shear| {:.3} px, max |irrotational| {:.3}, max |solenoidal| {:.3}\n",
            mean(0),
            mean(1),
            max_norm(&sf[2 * s], &sf[2 * s + 1]),
            max_norm(&hhd[4 * s + 2], &hhd[4 * s + 3]),
            max_norm(&hhd[4 * s], &hhd[4 * s + 1]),
        );
    }
    if !fonts {
        summary +=
            "  (no DejaVu font found: the picture has no labels; install fonts-dejavu-core)\n";
    }
    summary += &format!("wrote {}\n", args.out.display());
    print_text(&summary)
}

fn mean_of(grid: &[Vec<f32>]) -> f32 {
    let n = grid.iter().map(Vec::len).sum::<usize>().max(1);
    grid.iter().flatten().sum::<f32>() / n as f32
}
