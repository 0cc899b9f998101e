//! `tactile shear`: the shear field and its HHD from two sensor pairs of PNGs.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::Serialize;
use tactile::image_io::read_png;
use tactile::perception::Mode;

use crate::output::print_json;
use crate::perceive::shear;

/// Shear field and natural HHD of both sensors from PNG images.
///
/// Prints one JSON object: `shear_field` [4][rows][cols] (left u, left v,
/// right u, right v, pixels) and `hhd` [8][rows][cols] (left sol_u, sol_v,
/// irr_u, irr_v, then right), where the grid of a 320x427 GelSlim image
/// is 13x18.
#[derive(clap::Args)]
pub struct Args {
    /// Left sensor, base (undeformed) image.
    #[arg(long, value_name = "PNG")]
    left_base: PathBuf,
    /// Left sensor, current image.
    #[arg(long, value_name = "PNG")]
    left: PathBuf,
    /// Right sensor, base (undeformed) image.
    #[arg(long, value_name = "PNG")]
    right_base: PathBuf,
    /// Right sensor, current image.
    #[arg(long, value_name = "PNG")]
    right: PathBuf,
    /// Perception mode: `compat` reproduces the reference pipeline, `fast`
    /// runs the flow at half resolution.
    #[arg(long, default_value = "compat")]
    mode: Mode,
}

#[derive(Serialize)]
struct Output {
    mode: &'static str,
    shear_field: Vec<Vec<Vec<f32>>>,
    hhd: Vec<Vec<Vec<f32>>>,
}

pub fn run(args: &Args) -> Result<()> {
    let images = [&args.left_base, &args.left, &args.right_base, &args.right]
        .map(|path| read_png(path).map_err(anyhow::Error::from));
    let [lb, lc, rb, rc] = images;
    let (lb, lc, rb, rc) = (lb?, lc?, rb?, rc?);
    let size = lb.size();
    for (path, image) in [
        (&args.left, &lc),
        (&args.right_base, &rb),
        (&args.right, &rc),
    ] {
        if image.size() != size {
            bail!(
                "{} is {}x{} but {} is {}x{}: all four images must have one size",
                path.display(),
                image.rows(),
                image.cols(),
                args.left_base.display(),
                size.0,
                size.1
            );
        }
    }
    let (shear_field, hhd) = shear(&[(&lb, &lc), (&rb, &rc)], args.mode)?;
    print_json(&Output {
        mode: args.mode.name(),
        shear_field,
        hhd,
    })
}
