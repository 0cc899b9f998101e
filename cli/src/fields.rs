//! `tactile fields`: the pipeline on the bundled sample pair, drawn as a picture.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use tactile::frame::RgbImage;
use tactile::image_io::read_sample_pairs;
use tactile::perception::Mode;

use crate::output::print_text;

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
    let (sf, hhd) = crate::shear::shear(
        &[(&pair.left.0, &pair.left.1), (&pair.right.0, &pair.right.1)],
        args.mode,
    )?;
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let fonts = register_font();
    draw(&args.out, [&pair.left.1, &pair.right.1], &sf, &hhd, fonts)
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

fn max_norm(u: &[Vec<f32>], v: &[Vec<f32>]) -> f32 {
    u.iter()
        .flatten()
        .zip(v.iter().flatten())
        .map(|(a, b)| a.hypot(*b))
        .fold(0.0, f32::max)
}

/// Registers DejaVu Sans for the labels; false if it is not installed.
pub(crate) fn register_font() -> bool {
    const CANDIDATES: [&str; 2] = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
    ];
    for path in CANDIDATES {
        if let Ok(bytes) = std::fs::read(path) {
            // plotters keeps fonts for the life of the process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    false
}

const TITLE_H: u32 = 28;
const GAP: u32 = 8;

pub(crate) fn draw(
    out: &Path,
    images: [&RgbImage; 2],
    sf: &[Vec<Vec<f32>>],
    hhd: &[Vec<Vec<f32>>],
    fonts: bool,
) -> Result<()> {
    let (rows, cols) = images[0].size();
    let (pw, ph) = (cols as u32, rows as u32);
    let width = 3 * pw + 4 * GAP;
    let height = 2 * (ph + TITLE_H) + 3 * GAP;
    let mut buf = vec![255u8; (width * height * 3) as usize];
    // Paint the images first (dimmed for the HHD panels) straight into the
    // frame buffer, then draw on top with plotters.
    for (s, image) in images.iter().enumerate() {
        for panel in 0..3u32 {
            let (x0, y0) = panel_origin(panel, s as u32, pw, ph);
            let dim = if panel == 0 { 1.0 } else { 0.45 };
            for y in 0..rows {
                let src = &image.as_bytes()[y * cols * 3..(y + 1) * cols * 3];
                let at = (((y0 + y as u32) * width + x0) * 3) as usize;
                for (d, &v) in buf[at..at + cols * 3].iter_mut().zip(src) {
                    *d = (f32::from(v) * dim + 255.0 * (1.0 - dim) * 0.15) as u8;
                }
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let panels = [
            ("shear field", [0usize, 1], RGBColor(255, 220, 0)),
            ("irrotational (press)", [2, 3], RGBColor(255, 90, 60)),
            ("solenoidal (twist)", [0, 1], RGBColor(80, 200, 255)),
        ];
        for s in 0..2usize {
            for (p, (title, comps, colour)) in panels.iter().enumerate() {
                let (u, v) = if p == 0 {
                    (&sf[2 * s + comps[0]], &sf[2 * s + comps[1]])
                } else {
                    (&hhd[4 * s + comps[0]], &hhd[4 * s + comps[1]])
                };
                let (x0, y0) = panel_origin(p as u32, s as u32, pw, ph);
                let peak = max_norm(u, v);
                if fonts {
                    let side = if s == 0 { "left" } else { "right" };
                    let label = format!("{side}: {title}, max {peak:.2} px");
                    root.draw(&Text::new(
                        label,
                        (x0 as i32, y0 as i32 - TITLE_H as i32 + 6),
                        ("sans-serif", 17).into_font().color(&BLACK),
                    ))?;
                }
                draw_arrows(&root, (x0, y0), (rows, cols), u, v, peak, *colour)?;
            }
        }
        root.present()?;
    }
    let image = RgbImage::from_vec(height as usize, width as usize, buf)?;
    tactile::image_io::write_png(out, &image)?;
    Ok(())
}

fn panel_origin(panel: u32, side: u32, pw: u32, ph: u32) -> (u32, u32) {
    (
        GAP + panel * (pw + GAP),
        GAP + TITLE_H + side * (ph + TITLE_H + GAP),
    )
}

/// One arrow per grid cell from its centre, scaled so the longest is 1.2
/// cells long.
fn draw_arrows<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    origin: (u32, u32),
    (rows, cols): (usize, usize),
    u: &[Vec<f32>],
    v: &[Vec<f32>],
    peak: f32,
    colour: RGBColor,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (gr, gc) = (u.len(), u.first().map_or(0, Vec::len));
    if gr == 0 || gc == 0 {
        bail!("empty grid");
    }
    let cell = (rows as f32 / gr as f32).min(cols as f32 / gc as f32);
    let scale = if peak > 0.0 { 1.2 * cell / peak } else { 0.0 };
    let style = ShapeStyle::from(&colour).stroke_width(2);
    for y in 0..gr {
        for x in 0..gc {
            let cx = origin.0 as f32 + (x as f32 + 0.5) * cols as f32 / gc as f32;
            let cy = origin.1 as f32 + (y as f32 + 0.5) * rows as f32 / gr as f32;
            let (dx, dy) = (u[y][x] * scale, v[y][x] * scale);
            let (tx, ty) = (cx + dx, cy + dy);
            root.draw(&Circle::new((cx as i32, cy as i32), 1, style.filled()))?;
            if dx.hypot(dy) < 1.5 {
                continue;
            }
            root.draw(&PathElement::new(
                vec![(cx as i32, cy as i32), (tx as i32, ty as i32)],
                style,
            ))?;
            // Arrow head: two short strokes back from the tip.
            let (len, angle) = (dx.hypot(dy), dy.atan2(dx));
            let head = (0.3 * len).clamp(3.0, 8.0);
            for turn in [2.6f32, -2.6] {
                let a = angle + turn;
                let hx = tx + head * a.cos();
                let hy = ty + head * a.sin();
                root.draw(&PathElement::new(
                    vec![(tx as i32, ty as i32), (hx as i32, hy as i32)],
                    style,
                ))?;
            }
        }
    }
    Ok(())
}
