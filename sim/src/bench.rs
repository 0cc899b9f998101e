//! Latency of the perception pipeline, stage by stage, as `tactile bench`
//! reports it.
//!
//! Both modes run interleaved tick by tick on the same inputs, so machine
//! noise falls on both alike. Stage times are per sensor (both sensors'
//! samples pooled); the tick time is the whole two-sensor
//! [`Pipeline::process`]. Bases are set once per input pair, outside the
//! timing, as in operation (the base is captured at grasp).

use std::time::Instant;

use serde::Serialize;

use crate::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};
pub use tactile::controller::Stats;
use tactile::error::{Error, Result};
use tactile::frame::SensorId;
use tactile::image_io::SamplePair;
use tactile::perception::{Mode, Pipeline, PipelineConfig};
use tactile::sensor::TactileSensor;

/// Per-sensor stage latencies of one mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StageStats {
    /// Gray conversion and optical flow.
    pub flow: Stats,
    /// Block-mean grid.
    pub grid: Stats,
    /// Natural HHD.
    pub hhd: Stats,
}

/// Stage latencies of both modes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModeStages {
    /// `compat` mode.
    pub compat: StageStats,
    /// `fast` mode.
    pub fast: StageStats,
}

/// What `tactile bench` measures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// Whole tick, both sensors, `compat` mode.
    pub tick_compat: Stats,
    /// Whole tick, both sensors, `fast` mode.
    pub tick_fast: Stats,
    /// Per-sensor stages.
    pub stages: ModeStages,
    /// `[rows, cols]` of the images.
    pub image: [usize; 2],
    /// Where the images came from.
    pub input: String,
    /// Whether the two sensors ran in parallel.
    pub parallel: bool,
}

/// Options of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BenchOptions {
    /// Timed ticks per mode.
    pub ticks: usize,
    /// Untimed ticks per mode first.
    pub warmup: usize,
    /// Process the sensors in parallel (as in operation).
    pub parallel: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            ticks: 200,
            warmup: 10,
            parallel: true,
        }
    }
}

/// Synthetic GelSlim pairs at the full 320×427 size: one base, three
/// loads (shear, twist with press, a mix), for benchmarking without files.
pub fn synthetic_pairs() -> Result<Vec<SamplePair>> {
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 101))?;
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 202))?;
    let (lb, rb) = (left.read()?.image, right.read()?.image);
    let loads = [
        ContactLoad {
            shear: [4.0, 1.0],
            normal: 5.0,
            torsion: 0.0,
        },
        ContactLoad {
            shear: [0.0, 0.0],
            normal: 20.0,
            torsion: 0.02,
        },
        ContactLoad {
            shear: [-2.0, 3.0],
            normal: 10.0,
            torsion: -0.01,
        },
    ];
    loads
        .iter()
        .enumerate()
        .map(|(k, load)| {
            left.set_load(*load);
            right.set_load(*load);
            Ok(SamplePair {
                name: format!("synthetic{k}"),
                left: (lb.clone(), left.read()?.image),
                right: (rb.clone(), right.read()?.image),
            })
        })
        .collect()
}

struct Run {
    pipeline: Pipeline,
    ticks: Vec<f64>,
    flow: Vec<f64>,
    grid: Vec<f64>,
    hhd: Vec<f64>,
}

impl Run {
    fn tick(&mut self, pair: &SamplePair, change_base: bool, record: bool) -> Result<()> {
        if change_base {
            self.pipeline.set_base(SensorId::Left, &pair.left.0)?;
            self.pipeline.set_base(SensorId::Right, &pair.right.0)?;
        }
        let t = Instant::now();
        self.pipeline.process(&pair.left.1, &pair.right.1)?;
        let elapsed = t.elapsed();
        if record {
            self.ticks.push(elapsed.as_secs_f64() * 1e6);
            for side in SensorId::BOTH {
                let s = self.pipeline.stage_times(side);
                self.flow.push(s.flow.as_secs_f64() * 1e6);
                self.grid.push(s.grid.as_secs_f64() * 1e6);
                self.hhd.push(s.hhd.as_secs_f64() * 1e6);
            }
        }
        Ok(())
    }

    fn stages(&mut self) -> StageStats {
        StageStats {
            flow: Stats::from_samples(&mut self.flow),
            grid: Stats::from_samples(&mut self.grid),
            hhd: Stats::from_samples(&mut self.hhd),
        }
    }
}

/// Runs both modes interleaved over `pairs` (cycled).
///
/// Errors: no pairs, pairs of different sizes, or a pipeline error.
pub fn run(pairs: &[SamplePair], input: &str, options: BenchOptions) -> Result<BenchReport> {
    let first = pairs
        .first()
        .ok_or_else(|| Error::invalid("bench input", "no image pairs".to_string()))?;
    let (rows, cols) = first.left.0.size();
    if let Some(p) = pairs.iter().find(|p| p.left.0.size() != (rows, cols)) {
        return Err(Error::shape(
            "bench image pair",
            format!("{rows}x{cols} (as {})", first.name),
            format!("{}x{} ({})", p.left.0.rows(), p.left.0.cols(), p.name),
        ));
    }
    let make = |mode| -> Result<Run> {
        let config = PipelineConfig {
            mode,
            image_rows: rows,
            image_cols: cols,
            parallel: options.parallel,
            ..PipelineConfig::default()
        };
        Ok(Run {
            pipeline: Pipeline::new(config)?,
            ticks: Vec::with_capacity(options.ticks),
            flow: Vec::with_capacity(2 * options.ticks),
            grid: Vec::with_capacity(2 * options.ticks),
            hhd: Vec::with_capacity(2 * options.ticks),
        })
    };
    let mut compat = make(Mode::Compat)?;
    let mut fast = make(Mode::Fast)?;
    // Bases change only when the pair does; with one base for all pairs
    // (synthetic input) they are set once.
    let shared_base = pairs
        .iter()
        .all(|p| p.left.0 == first.left.0 && p.right.0 == first.right.0);
    for i in 0..options.warmup + options.ticks {
        let pair = &pairs[i % pairs.len()];
        let change_base = i == 0 || (!shared_base && pairs.len() > 1);
        let record = i >= options.warmup;
        compat.tick(pair, change_base, record)?;
        fast.tick(pair, change_base, record)?;
    }
    Ok(BenchReport {
        tick_compat: Stats::from_samples(&mut compat.ticks),
        tick_fast: Stats::from_samples(&mut fast.ticks),
        stages: ModeStages {
            compat: compat.stages(),
            fast: fast.stages(),
        },
        image: [rows, cols],
        input: input.to_string(),
        parallel: options.parallel,
    })
}
