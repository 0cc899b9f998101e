//! The dataset D = {(representation, velocity)} (paper §3.C, §4.A): built
//! from recordings with the SDK's own perception code (the code deployment
//! runs), then filtered, augmented and split as the paper describes.
//!
//! Every frame pair of a recording becomes one sample: its shear field and
//! HHD (and, if asked, the TAC images), labelled with the recorded
//! end-effector twist (tool frame) nearest in time. Recordings are worked
//! on in parallel, one per core; the result is in recording order whatever
//! the scheduling, so the same inputs give the same bytes.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tactile::frame::SensorId;
use tactile::perception::{Mode, Pipeline, PipelineConfig, Representation};
use tactile::record::{RecordedFrame, Recording};

use crate::error::{Error, Result};

/// Cells of the 13×18 grid.
pub const GRID: (usize, usize) = (13, 18);

/// How samples are computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildOptions {
    /// Perception mode (the model's `tactile.preprocessing`).
    pub mode: Mode,
    /// Also keep the TAC images at this size (rows, cols).
    pub tac: Option<(usize, usize)>,
    /// Largest gap between a frame and the twist that labels it, ns.
    pub label_tolerance_ns: u64,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            mode: Mode::Fast,
            tac: None,
            label_tolerance_ns: 20_000_000,
        }
    }
}

/// Samples, flat and row-major: sample `i` of a field with `c` channels is
/// `data[i * c * cells .. (i + 1) * c * cells]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dataset {
    /// Perception mode the fields were computed with.
    pub mode: Mode,
    /// HHD, `[N, 8, 13, 18]`.
    pub hhd: Vec<f32>,
    /// Shear field, `[N, 4, 13, 18]`, pixels.
    pub sf: Vec<f32>,
    /// TAC images `[N, 6, rows, cols]` as bytes (value × 255), if built.
    pub tac: Vec<u8>,
    /// TAC image size (0 × 0 when not built).
    pub tac_size: (usize, usize),
    /// Velocity label, tool frame, m/s, `[N, 3]`.
    pub velocity: Vec<f32>,
    /// Episode (recording) of each sample.
    pub episode: Vec<u32>,
    /// Capture time of each sample in its recording, s.
    pub t_s: Vec<f32>,
}

/// Which representation a model reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Repr {
    /// The HHD, 8 channels.
    Hhd,
    /// The shear field, 4 channels.
    Sf,
    /// The raw images, 6 channels.
    Tac,
}

impl Repr {
    /// The metadata name.
    pub fn name(self) -> &'static str {
        match self {
            Repr::Hhd => "hhd",
            Repr::Sf => "sf",
            Repr::Tac => "tac",
        }
    }
}

impl Dataset {
    /// Samples.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }

    /// Distinct episodes.
    pub fn episodes(&self) -> usize {
        self.episode
            .iter()
            .collect::<std::collections::HashSet<_>>()
            .len()
    }

    /// `[channels, rows, cols]` of one sample of `repr`.
    pub fn shape(&self, repr: Repr) -> [usize; 3] {
        match repr {
            Repr::Hhd => [8, GRID.0, GRID.1],
            Repr::Sf => [4, GRID.0, GRID.1],
            Repr::Tac => [6, self.tac_size.0, self.tac_size.1],
        }
    }

    /// Sample `i` of `repr` as f32.
    pub fn sample(&self, repr: Repr, i: usize, out: &mut Vec<f32>) {
        let [c, h, w] = self.shape(repr);
        let n = c * h * w;
        match repr {
            Repr::Hhd => out.extend_from_slice(&self.hhd[i * n..(i + 1) * n]),
            Repr::Sf => out.extend_from_slice(&self.sf[i * n..(i + 1) * n]),
            Repr::Tac => out.extend(
                self.tac[i * n..(i + 1) * n]
                    .iter()
                    .map(|&b| b as f32 / 255.0),
            ),
        }
    }

    /// Whether `repr` was built.
    pub fn has(&self, repr: Repr) -> bool {
        repr != Repr::Tac
            || (self.tac_size.0 > 0
                && self.tac.len() == self.len() * 6 * self.tac_size.0 * self.tac_size.1)
    }

    /// Speed of sample `i`, m/s.
    pub fn speed(&self, i: usize) -> f32 {
        let v = &self.velocity[i * 3..i * 3 + 3];
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    fn append(&mut self, mut other: Dataset) {
        self.hhd.append(&mut other.hhd);
        self.sf.append(&mut other.sf);
        self.tac.append(&mut other.tac);
        self.tac_size = other.tac_size;
        self.velocity.append(&mut other.velocity);
        self.episode.append(&mut other.episode);
        self.t_s.append(&mut other.t_s);
    }

    /// Writes the dataset as safetensors (`hhd`, `sf`, `velocity`,
    /// `episode`, `t_s`, and `tac` if built) with a JSON sidecar
    /// (`<file>.json`) naming the mode.
    pub fn save(&self, path: &Path) -> Result<()> {
        let n = self.len();
        let cpu = &Device::Cpu;
        let mut tensors = HashMap::new();
        tensors.insert(
            "hhd",
            Tensor::from_slice(&self.hhd, (n, 8, GRID.0, GRID.1), cpu)?,
        );
        tensors.insert(
            "sf",
            Tensor::from_slice(&self.sf, (n, 4, GRID.0, GRID.1), cpu)?,
        );
        tensors.insert("velocity", Tensor::from_slice(&self.velocity, (n, 3), cpu)?);
        tensors.insert("episode", Tensor::from_slice(&self.episode, n, cpu)?);
        tensors.insert("t_s", Tensor::from_slice(&self.t_s, n, cpu)?);
        if self.has(Repr::Tac) && self.tac_size.0 > 0 {
            let (h, w) = self.tac_size;
            tensors.insert("tac", Tensor::from_slice(&self.tac, (n, 6, h, w), cpu)?);
        }
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
        }
        candle_core::safetensors::save(&tensors, path)?;
        let side = serde_json::json!({
            "mode": self.mode.name(),
            "samples": n,
            "episodes": self.episodes(),
            "tac_size": [self.tac_size.0, self.tac_size.1],
        });
        let side_path = sidecar(path);
        std::fs::write(
            &side_path,
            serde_json::to_vec_pretty(&side).unwrap_or_default(),
        )
        .map_err(Error::io(side_path))?;
        Ok(())
    }

    /// Reads what [`Dataset::save`] wrote.
    pub fn load(path: &Path) -> Result<Dataset> {
        let side_path = sidecar(path);
        let side: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&side_path).map_err(Error::io(&side_path))?)
                .map_err(|e| {
                    Error::invalid("dataset sidecar", format!("{}: {e}", side_path.display()))
                })?;
        let mode: Mode = side["mode"].as_str().unwrap_or("").parse()?;
        let tensors = candle_core::safetensors::load(path, &Device::Cpu)?;
        let get = |name: &str| {
            tensors.get(name).ok_or_else(|| {
                Error::invalid(
                    "dataset",
                    format!("{} has no tensor {name:?}", path.display()),
                )
            })
        };
        let f32s = |name: &str| -> Result<Vec<f32>> {
            Ok(get(name)?.flatten_all()?.to_dtype(DType::F32)?.to_vec1()?)
        };
        let mut d = Dataset {
            mode,
            hhd: f32s("hhd")?,
            sf: f32s("sf")?,
            velocity: f32s("velocity")?,
            episode: get("episode")?.to_vec1::<u32>()?,
            t_s: f32s("t_s")?,
            ..Dataset::default()
        };
        if let Some(tac) = tensors.get("tac") {
            let dims = tac.dims().to_vec();
            d.tac_size = (dims[2], dims[3]);
            d.tac = tac.flatten_all()?.to_vec1::<u8>()?;
        }
        let n = d.len();
        let cells = GRID.0 * GRID.1;
        if d.hhd.len() != n * 8 * cells || d.sf.len() != n * 4 * cells || d.velocity.len() != n * 3
        {
            return Err(Error::invalid(
                "dataset",
                format!(
                    "{}: tensors disagree on the sample count {n}",
                    path.display()
                ),
            ));
        }
        Ok(d)
    }
}

fn sidecar(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".json");
    PathBuf::from(s)
}

/// Left and right frames paired by capture time (each left frame with the
/// right frame nearest to it, within half the left stream's period).
fn pair_frames(recording: &Recording) -> Vec<(&RecordedFrame, &RecordedFrame)> {
    let [left, right] = &recording.frames;
    let period = left
        .windows(2)
        .map(|w| w[1].capture_ns.saturating_sub(w[0].capture_ns))
        .min()
        .unwrap_or(33_333_333)
        .max(1);
    let mut pairs = Vec::with_capacity(left.len());
    let mut j = 0;
    for l in left {
        while j + 1 < right.len()
            && right[j + 1].capture_ns.abs_diff(l.capture_ns)
                <= right[j].capture_ns.abs_diff(l.capture_ns)
        {
            j += 1;
        }
        if let Some(r) = right.get(j) {
            if r.capture_ns.abs_diff(l.capture_ns) <= period / 2 {
                pairs.push((l, r));
            }
        }
    }
    pairs
}

/// The pipelines a dataset is built with, for `rows × cols` images: the
/// HHD one (which also gives the shear field) and, if asked, the TAC one.
/// Serial: the builder runs one per core.
pub(crate) fn pipelines(
    options: &BuildOptions,
    rows: usize,
    cols: usize,
) -> Result<(Pipeline, Option<Pipeline>)> {
    let config = PipelineConfig {
        mode: options.mode,
        representation: Representation::Hhd,
        image_rows: rows,
        image_cols: cols,
        parallel: false,
    };
    let tac = match options.tac {
        Some((r, c)) => Some(Pipeline::new(PipelineConfig {
            representation: Representation::Tactile { rows: r, cols: c },
            ..config
        })?),
        None => None,
    };
    Ok((Pipeline::new(config)?, tac))
}

/// The samples of one recording (episode `episode`). The base images are
/// the recording's base images, or each sensor's first frame.
pub fn from_recording(
    recording: &Recording,
    episode: u32,
    options: &BuildOptions,
) -> Result<Dataset> {
    let (rows, cols) = recording
        .image_size()
        .ok_or_else(|| Error::invalid("recording", "it holds no images"))?;
    let (mut pipeline, mut tac_pipeline) = pipelines(options, rows, cols)?;
    for side in [SensorId::Left, SensorId::Right] {
        let base = recording
            .base(side)
            .or_else(|| recording.frames[side.index()].first())
            .ok_or_else(|| Error::invalid("recording", format!("no {} frames", side.name())))?;
        pipeline.set_base(side, &base.image)?;
    }
    let t0 = recording.frames[0].first().map_or(0, |f| f.capture_ns);
    let mut d = Dataset {
        mode: options.mode,
        tac_size: options.tac.unwrap_or((0, 0)),
        ..Dataset::default()
    };
    for (l, r) in pair_frames(recording) {
        let Some(v) = recording.twist_at(l.capture_ns, options.label_tolerance_ns) else {
            continue;
        };
        pipeline.process(&l.image, &r.image)?;
        let hhd = pipeline
            .hhd()
            .ok_or_else(|| Error::invalid("pipeline", "computed no HHD"))?;
        d.hhd.extend_from_slice(hhd.as_slice());
        d.sf.extend_from_slice(pipeline.shear_field().as_slice());
        if let Some(tp) = tac_pipeline.as_mut() {
            let t = tp.process(&l.image, &r.image)?;
            d.tac.extend(
                t.as_slice()
                    .iter()
                    .map(|&x| (x * 255.0).round().clamp(0.0, 255.0) as u8),
            );
        }
        d.velocity.extend(v.iter().map(|&x| x as f32));
        d.episode.push(episode);
        d.t_s.push((l.capture_ns.saturating_sub(t0)) as f32 * 1e-9);
    }
    Ok(d)
}

/// Runs `job(k)` for `k` in `0..count` on `workers` threads (a rayon pool
/// of that size) and returns the results in order of `k`, or one of the
/// errors (rayon stops taking jobs after an error); `done` is called after
/// each job.
pub fn parallel_map<T: Send>(
    count: usize,
    workers: usize,
    job: impl Fn(usize) -> Result<T> + Sync,
    done: impl Fn() + Sync,
) -> Result<Vec<T>> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(workers.clamp(1, count.max(1)))
        .build()
        .map_err(|e| Error::invalid("workers", format!("cannot start {workers} threads: {e}")))?;
    pool.install(|| {
        (0..count)
            .into_par_iter()
            .map(|k| {
                let r = job(k);
                done();
                r
            })
            .collect()
    })
}

/// The samples of several recordings, episode `k` for `paths[k]`.
pub fn from_recordings(
    paths: &[PathBuf],
    options: &BuildOptions,
    workers: usize,
    done: impl Fn() + Sync,
) -> Result<Dataset> {
    let parts = parallel_map(
        paths.len(),
        workers,
        |k| {
            let recording = Recording::open(&paths[k])?;
            from_recording(&recording, k as u32, options)
        },
        done,
    )?;
    Ok(concat(options, parts))
}

/// The parts, one after the other.
pub fn concat(options: &BuildOptions, parts: Vec<Dataset>) -> Dataset {
    let mut all = Dataset {
        mode: options.mode,
        tac_size: options.tac.unwrap_or((0, 0)),
        ..Dataset::default()
    };
    for p in parts {
        all.append(p);
    }
    all
}

/// The paper's filter: keeps samples with speed ≥ `factor` × the median
/// speed (the paper: factor 2, "many samples contained near-zero
/// velocities").
pub fn keep_moving(d: &Dataset, factor: f32) -> Vec<usize> {
    let mut speeds: Vec<f32> = (0..d.len()).map(|i| d.speed(i)).collect();
    if speeds.is_empty() {
        return Vec::new();
    }
    let mut sorted = speeds.clone();
    sorted.sort_by(f32::total_cmp);
    let median = sorted[sorted.len() / 2];
    let threshold = factor * median;
    speeds
        .drain(..)
        .enumerate()
        .filter(|(_, s)| *s >= threshold)
        .map(|(i, _)| i)
        .collect()
}

/// How samples are split into train, validation and test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SplitKind {
    /// Random samples, 80/10/10, after augmentation (the paper's): noisy
    /// copies of one frame, and its neighbours, land on both sides.
    Sample,
    /// Whole episodes, 80/10/10, augmentation on the training side only:
    /// validation and test see objects and motions training never saw.
    Episode,
}

/// Indices of the three parts.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Split {
    /// Training.
    pub train: Vec<usize>,
    /// Validation (model selection).
    pub val: Vec<usize>,
    /// Test (reported only).
    pub test: Vec<usize>,
}

/// Splits `items` (indices into `d`) 80/10/10 by `kind`, shuffled by `seed`.
pub fn split(d: &Dataset, items: &[usize], kind: SplitKind, seed: u64) -> Split {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5b117);
    match kind {
        SplitKind::Sample => {
            let mut v = items.to_vec();
            v.shuffle(&mut rng);
            let n_train = v.len() * 8 / 10;
            let n_val = v.len() / 10;
            let test = v.split_off(n_train + n_val);
            let val = v.split_off(n_train);
            Split {
                train: v,
                val,
                test,
            }
        }
        SplitKind::Episode => {
            let mut episodes: Vec<u32> = items.iter().map(|&i| d.episode[i]).collect();
            episodes.sort_unstable();
            episodes.dedup();
            episodes.shuffle(&mut rng);
            let n = episodes.len();
            let n_val = (n / 10).max(usize::from(n >= 3));
            let n_test = n_val;
            let part = |e: u32| {
                let k = episodes.iter().position(|&x| x == e).unwrap_or(0);
                if k < n_val {
                    1
                } else if k < n_val + n_test {
                    2
                } else {
                    0
                }
            };
            let mut s = Split::default();
            for &i in items {
                match part(d.episode[i]) {
                    1 => s.val.push(i),
                    2 => s.test.push(i),
                    _ => s.train.push(i),
                }
            }
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy(n: usize, episodes: u32) -> Dataset {
        let cells = GRID.0 * GRID.1;
        Dataset {
            mode: Mode::Fast,
            hhd: vec![0.0; n * 8 * cells],
            sf: vec![0.0; n * 4 * cells],
            velocity: (0..n).flat_map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect(),
            episode: (0..n).map(|i| (i as u32 * episodes) / n as u32).collect(),
            t_s: vec![0.0; n],
            ..Dataset::default()
        }
    }

    #[test]
    fn filter_keeps_samples_at_twice_the_median_speed_or_more() {
        let d = toy(101, 5);
        // Speeds 0.00 .. 1.00; median 0.50; threshold 1.00.
        assert_eq!(keep_moving(&d, 2.0), vec![100]);
        assert_eq!(keep_moving(&d, 1.0).len(), 51);
    }

    #[test]
    fn episode_split_never_shares_an_episode() {
        let d = toy(620, 62);
        let items: Vec<usize> = (0..620).collect();
        let s = split(&d, &items, SplitKind::Episode, 3);
        let eps = |v: &[usize]| {
            let mut e: Vec<u32> = v.iter().map(|&i| d.episode[i]).collect();
            e.sort_unstable();
            e.dedup();
            e
        };
        let (tr, va, te) = (eps(&s.train), eps(&s.val), eps(&s.test));
        assert_eq!((tr.len(), va.len(), te.len()), (50, 6, 6));
        assert!(va.iter().chain(&te).all(|e| !tr.contains(e)));
        assert!(va.iter().all(|e| !te.contains(e)));
        assert_eq!(s.train.len() + s.val.len() + s.test.len(), 620);
    }

    #[test]
    fn sample_split_is_80_10_10_and_seeded() {
        let d = toy(1000, 10);
        let items: Vec<usize> = (0..1000).collect();
        let a = split(&d, &items, SplitKind::Sample, 1);
        assert_eq!((a.train.len(), a.val.len(), a.test.len()), (800, 100, 100));
        assert_eq!(a, split(&d, &items, SplitKind::Sample, 1));
        assert_ne!(a, split(&d, &items, SplitKind::Sample, 2));
    }

    #[test]
    fn save_and_load_round_trip() {
        let mut d = toy(7, 2);
        d.hhd[5] = 1.5;
        d.sf[9] = -2.0;
        let dir = std::env::temp_dir().join(format!("tactile-ds-{}", std::process::id()));
        let path = dir.join("d.safetensors");
        d.save(&path).unwrap();
        assert_eq!(Dataset::load(&path).unwrap(), d);
        std::fs::remove_dir_all(dir).ok();
    }
}
