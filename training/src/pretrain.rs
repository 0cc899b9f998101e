//! The pre-training set (paper §4.C, "a dataset with a larger distribution
//! of tactile information than the imitation learning dataset"): contacts
//! the demonstrations never make. Each sample is a pair of synthetic gels
//! under independent random loads — shear in any direction up to 8 N,
//! pressing from nothing to 30 N beyond the grip, torsion — on random
//! objects, with random gel stiffness and lighting, taken through the same
//! perception as the demonstrations.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactile::frame::{RgbImage, SensorId};
use tactile_sim::GraspedObject;
use tactile_sim::synthetic::{ContactLoad, Lighting, SyntheticConfig, SyntheticGelSlim};

use crate::dataset::{BuildOptions, Dataset, parallel_map};
use crate::error::Result;

/// Samples per job (a job reuses its pipelines).
const CHUNK: usize = 50;

/// `samples` random contacts computed in `mode`, on `workers` threads.
/// Labels are zero (the set is for reconstruction only).
pub fn contact_set(
    samples: usize,
    seed: u64,
    options: &BuildOptions,
    workers: usize,
    done: impl Fn() + Sync,
) -> Result<Dataset> {
    let jobs = samples.div_ceil(CHUNK);
    let parts = parallel_map(
        jobs,
        workers,
        |k| chunk(k, (samples - k * CHUNK).min(CHUNK), seed, options),
        done,
    )?;
    Ok(crate::dataset::concat(options, parts))
}

/// Jobs [`contact_set`] runs (for a progress bar).
pub fn jobs(samples: usize) -> usize {
    samples.div_ceil(CHUNK)
}

fn random_load(rng: &mut ChaCha8Rng, grip: f64) -> ContactLoad {
    let angle = rng.random_range(0.0..std::f64::consts::TAU);
    let shear = 8.0 * rng.random_range(0.0f64..1.0).sqrt();
    ContactLoad {
        shear: [shear * angle.cos(), shear * angle.sin()],
        normal: grip + rng.random_range(-0.5 * grip..30.0),
        torsion: rng.random_range(-0.05..0.05),
    }
}

fn chunk(k: usize, n: usize, seed: u64, options: &BuildOptions) -> Result<Dataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (k as u64).wrapping_mul(0x9E37_79B9));
    let (rows, cols) = (tactile::frame::GELSLIM_ROWS, tactile::frame::GELSLIM_COLS);
    let (mut pipeline, mut tac) = crate::dataset::pipelines(options, rows, cols)?;
    let mut d = Dataset {
        mode: options.mode,
        tac_size: options.tac.unwrap_or((0, 0)),
        ..Dataset::default()
    };
    let mut base = [RgbImage::new(rows, cols), RgbImage::new(rows, cols)];
    let mut current = [RgbImage::new(rows, cols), RgbImage::new(rows, cols)];
    // One printed texture per side and job; objects, gels and lights vary
    // per sample.
    let mut gels = [
        SyntheticGelSlim::new(SyntheticConfig::with_size(
            SensorId::Left,
            rng.random(),
            rows,
            cols,
        ))?,
        SyntheticGelSlim::new(SyntheticConfig::with_size(
            SensorId::Right,
            rng.random(),
            rows,
            cols,
        ))?,
    ];
    for i in 0..n {
        let object = GraspedObject::random(rng.random());
        let grip = rng.random_range(5.0..25.0);
        for side in [SensorId::Left, SensorId::Right] {
            let s = side.index();
            let gel = &mut gels[s];
            let reference = SyntheticConfig::with_size(side, 0, rows, cols);
            let mut gain = reference.gain;
            let scale = rng.random_range(0.7..1.3);
            gain.shear_px_per_n *= scale;
            gain.dilation_px_per_n *= scale;
            gain.torsion_rad_per_nm *= scale;
            let lighting = Lighting {
                brightness: rng.random_range(0.75..1.2),
                tint: std::array::from_fn(|_| rng.random_range(0.85..1.05)),
                gradient: std::array::from_fn(|_| rng.random_range(-0.15..0.15)),
            };
            gel.set_contact_model(object.patch(&reference.patch), gain, lighting)?;
            let at_grasp = ContactLoad {
                normal: grip,
                ..ContactLoad::default()
            };
            let seq = 2 * i as u64;
            gel.render(&at_grasp, seq, base[s].as_bytes_mut())?;
            gel.render(
                &random_load(&mut rng, grip),
                seq + 1,
                current[s].as_bytes_mut(),
            )?;
            pipeline.set_base(side, &base[s])?;
        }
        pipeline.process(&current[0], &current[1])?;
        if let Some(h) = pipeline.hhd() {
            d.hhd.extend_from_slice(h.as_slice());
        }
        d.sf.extend_from_slice(pipeline.shear_field().as_slice());
        if let Some(tp) = tac.as_mut() {
            let t = tp.process(&current[0], &current[1])?;
            d.tac.extend(
                t.as_slice()
                    .iter()
                    .map(|&x| (x * 255.0).round().clamp(0.0, 255.0) as u8),
            );
        }
        d.velocity.extend([0.0; 3]);
        d.episode.push((k * CHUNK + i) as u32);
        d.t_s.push(0.0);
    }
    Ok(d)
}
