//! The two-sensor pipeline: per side gray → flow → grid → HHD (or TAC), the
//! right side on a worker thread, results packed in the contract layouts.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::farneback::{Farneback, FarnebackParams};
use super::gray::rgb_to_gray;
use super::grid::GridReducer;
use super::hhd::{HhdParts, HhdScratch, MAX_HHD_CELLS, NaturalHhd};
use super::mounting::{MountingCorrection, SensorMounting};
use super::tac::TacResizer;
use super::worker::Worker;
use super::{BLOCK, Mode, PipelineConfig, Representation, Tensor};

use crate::error::{Error, Result};
use crate::frame::{RgbImage, SensorId};

/// The fast mode's flow parameters: the reference ones with the window and
/// the pyramid halved along with the image.
pub(super) const FAST_PARAMS: FarnebackParams = FarnebackParams {
    levels: 2,
    win_size: 23,
    ..FarnebackParams::REFERENCE
};

/// Turns left/right GelSlim images into the configured representation.
///
/// Construction allocates every buffer; [`Pipeline::process`] then allocates
/// nothing. With `parallel` set, the pipeline owns one worker thread, joined
/// on drop.
pub struct Pipeline {
    config: PipelineConfig,
    left: Option<Box<SideJob>>,
    right: Option<Box<SideJob>>,
    worker: Option<Worker<SideJob>>,
    shear: Tensor,
    hhd: Option<Tensor>,
    tensor: Tensor,
}

/// One side's state and its input, handed to the worker as a whole.
struct SideJob {
    side: Side,
    input: RgbImage,
    result: Result<()>,
}

fn run_job(job: &mut SideJob) {
    let SideJob {
        side,
        input,
        result,
    } = job;
    *result = side.process(input);
}

/// Everything one sensor needs, preallocated.
struct Side {
    id: SensorId,
    mode: Mode,
    rows: usize,
    cols: usize,
    gray: Vec<u8>,
    /// The gray image halved (fast mode).
    half: Vec<u8>,
    flow: Option<Farneback>,
    reducer: Option<GridReducer>,
    /// `[row][col][u, v]`, after the mounting correction.
    grid: Vec<f32>,
    /// The sensor's mounting and its correction (`None`: the reference).
    mounting: SensorMounting,
    correction: Option<MountingCorrection>,
    hhd: Option<HhdStage>,
    tac: Option<(TacResizer, Vec<f32>)>,
    timing: StageTimes,
}

/// How long each stage of one sensor's last tick took.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// Gray conversion (and halving, in fast mode) plus optical flow.
    pub flow: Duration,
    /// Reduction of the dense flow to the grid.
    pub grid: Duration,
    /// Natural HHD of the grid (zero unless the representation is HHD).
    pub hhd: Duration,
    /// Resizing for the TAC representation (zero otherwise).
    pub tac: Duration,
}

struct HhdStage {
    operator: Arc<NaturalHhd<f32>>,
    parts: HhdParts<f32>,
    scratch: HhdScratch<f32>,
}

impl Pipeline {
    /// Builds a pipeline, allocating all its buffers (and its worker thread
    /// when `config.parallel`).
    pub fn new(config: PipelineConfig) -> Result<Self> {
        let (rows, cols) = (config.image_rows, config.image_cols);
        RgbImage::check_dims("image size", rows, cols)?;
        if rows < BLOCK || cols < BLOCK {
            return Err(Error::invalid(
                "image size",
                format!("{rows}x{cols}: need at least {BLOCK}x{BLOCK}"),
            ));
        }
        let (gr, gc) = config.grid_size();
        if config.representation == Representation::Hhd && gr * gc > MAX_HHD_CELLS {
            return Err(Error::invalid(
                "image size",
                format!(
                    "{rows}x{cols} makes a {gr}x{gc} grid; the HHD's dense operator takes at \
                     most {MAX_HHD_CELLS} cells (about 1600x1600 pixels)"
                ),
            ));
        }
        let operator = match config.representation {
            Representation::Hhd => Some(Arc::new(NaturalHhd::<f32>::new(gr, gc, [1.0, 1.0])?)),
            _ => None,
        };
        let make_side = |id| -> Result<Box<SideJob>> {
            Ok(Box::new(SideJob {
                side: Side::new(id, &config, operator.clone())?,
                input: RgbImage::new(rows, cols),
                result: Ok(()),
            }))
        };
        let worker = if config.parallel {
            Some(Worker::spawn("tactile-perception", run_job)?)
        } else {
            None
        };
        Ok(Pipeline {
            left: Some(make_side(SensorId::Left)?),
            right: Some(make_side(SensorId::Right)?),
            worker,
            shear: Tensor::zeros([4, gr, gc]),
            hhd: operator.map(|_| Tensor::zeros([8, gr, gc])),
            tensor: Tensor::zeros(config.tensor_shape()),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Sets (or replaces: a re-tare) one sensor's base image, the undeformed
    /// gel captured at grasp. Expands it once for all later ticks.
    pub fn set_base(&mut self, side: SensorId, image: &RgbImage) -> Result<()> {
        self.side_mut(side)?.side.set_base(image)
    }

    /// Sets how a sensor is mounted against the reference gripper: from
    /// then on its grid field is corrected to what the reference sensor
    /// would have measured (turned back, divided by the gel gain) before the
    /// HHD and the policy. Builds the correction's tables once.
    ///
    /// Errors: an impossible mounting (non-finite, gain outside
    /// [`super::GAIN_RANGE`]); a mounting other than the reference with the
    /// TAC representation, whose raw images a correction cannot make into
    /// the reference sensor's ([`crate::ErrorKind::InvalidArgument`]). The
    /// pipeline is left as it was.
    pub fn set_mounting(&mut self, side: SensorId, mounting: &SensorMounting) -> Result<()> {
        if !self.config.representation.needs_flow() && !mounting.is_reference() {
            mounting.validate()?;
            return Err(Error::invalid(
                "sensor mounting",
                format!(
                    "{} sensor: the tac representation takes the raw images, which no \
                     correction makes into the reference sensor's; only the reference \
                     mounting (0 rad, gain 1) applies",
                    side.name()
                ),
            ));
        }
        let (rows, cols) = (self.config.image_rows, self.config.image_cols);
        let (gr, gc) = self.config.grid_size();
        let correction = MountingCorrection::new(mounting, rows, cols, gr, gc)?;
        let job = self.side_mut(side)?;
        job.side.mounting = *mounting;
        job.side.correction = correction;
        Ok(())
    }

    /// How a sensor is mounted (as last set; the reference by default).
    pub fn mounting(&self, side: SensorId) -> SensorMounting {
        self.side_ref(side)
            .map_or(SensorMounting::REFERENCE, |j| j.side.mounting)
    }

    /// Whether a sensor has a base image (always true for TAC, which needs none).
    pub fn has_base(&self, side: SensorId) -> bool {
        let job = match side {
            SensorId::Left => &self.left,
            SensorId::Right => &self.right,
        };
        job.as_ref().is_some_and(|j| j.side.has_base())
    }

    /// Processes one synchronised pair and returns the representation tensor.
    /// Allocates nothing.
    ///
    /// Errors: either image of the wrong size; a sensor without a base image;
    /// a dead worker thread (the pipeline is then unusable).
    pub fn process(&mut self, left: &RgbImage, right: &RgbImage) -> Result<&Tensor> {
        crate::fault_injection::check(crate::fault_injection::Stage::Perception);
        let (rows, cols) = (self.config.image_rows, self.config.image_cols);
        left.check_size("left image", rows, cols)?;
        right.check_size("right image", rows, cols)?;
        for id in SensorId::BOTH {
            if !self.has_base(id) {
                return Err(Error::NotTared { side: id.name() });
            }
        }
        let mut right_job = self
            .right
            .take()
            .ok_or(Error::Internal("perception worker lost the right sensor"))?;
        right_job.input.copy_from(right);
        let left_job = self
            .left
            .as_mut()
            .ok_or(Error::Internal("left sensor state missing"))?;
        let (left_result, right_job) = match &self.worker {
            Some(worker) => {
                worker.submit(right_job)?;
                let left_result = left_job.side.process(left);
                (left_result, worker.wait()?)
            }
            None => {
                let left_result = left_job.side.process(left);
                run_job(&mut right_job);
                (left_result, right_job)
            }
        };
        let right_result = std::mem::replace(&mut self.right.insert(right_job).result, Ok(()));
        left_result?;
        right_result?;
        self.pack();
        Ok(&self.tensor)
    }

    /// The shear field of the last tick, `[4, rows, cols]` (SF and HHD
    /// representations; zeros for TAC).
    pub fn shear_field(&self) -> &Tensor {
        &self.shear
    }

    /// The HHD of the last tick, `[8, rows, cols]` (HHD representation only).
    pub fn hhd(&self) -> Option<&Tensor> {
        self.hhd.as_ref()
    }

    /// The last tensor returned by [`Pipeline::process`].
    pub fn tensor(&self) -> &Tensor {
        &self.tensor
    }

    /// A side's grid field, `[row][col][u, v]` (after the mounting correction).
    pub fn grid_field(&self, side: SensorId) -> Option<&[f32]> {
        self.side_ref(side).map(|j| j.side.grid.as_slice())
    }

    /// How long each stage of a side's last tick took.
    pub fn stage_times(&self, side: SensorId) -> StageTimes {
        self.side_ref(side)
            .map(|j| j.side.timing)
            .unwrap_or_default()
    }

    fn side_ref(&self, side: SensorId) -> Option<&SideJob> {
        match side {
            SensorId::Left => self.left.as_deref(),
            SensorId::Right => self.right.as_deref(),
        }
    }

    fn side_mut(&mut self, side: SensorId) -> Result<&mut SideJob> {
        let job = match side {
            SensorId::Left => self.left.as_deref_mut(),
            SensorId::Right => self.right.as_deref_mut(),
        };
        job.ok_or(Error::Internal("sensor state missing"))
    }

    /// Copies the sides' results into the contract layouts.
    fn pack(&mut self) {
        let [_, gr, gc] = self.shear.shape();
        let cells = gr * gc;
        for (s, job) in [&self.left, &self.right].into_iter().enumerate() {
            let Some(job) = job else { continue };
            let side = &job.side;
            if self.config.representation.needs_flow() {
                let sf = self.shear.as_mut_slice();
                for (i, uv) in side.grid.chunks_exact(2).enumerate() {
                    sf[(2 * s) * cells + i] = uv[0];
                    sf[(2 * s + 1) * cells + i] = uv[1];
                }
            }
            if let (Some(hhd), Some(stage)) = (&mut self.hhd, &side.hhd) {
                let out = hhd.as_mut_slice();
                let base = 4 * s * cells;
                for i in 0..cells {
                    out[base + i] = stage.parts.solenoidal[2 * i];
                    out[base + cells + i] = stage.parts.solenoidal[2 * i + 1];
                    out[base + 2 * cells + i] = stage.parts.irrotational[2 * i];
                    out[base + 3 * cells + i] = stage.parts.irrotational[2 * i + 1];
                }
            }
            if let Some((_, planes)) = &side.tac {
                let n = planes.len();
                self.tensor.as_mut_slice()[s * n..(s + 1) * n].copy_from_slice(planes);
            }
        }
        match self.config.representation {
            Representation::ShearField => self
                .tensor
                .as_mut_slice()
                .copy_from_slice(self.shear.as_slice()),
            Representation::Hhd => {
                if let Some(hhd) = &self.hhd {
                    self.tensor.as_mut_slice().copy_from_slice(hhd.as_slice());
                }
            }
            Representation::Tactile { .. } => {}
        }
    }
}

impl Side {
    fn new(
        id: SensorId,
        config: &PipelineConfig,
        operator: Option<Arc<NaturalHhd<f32>>>,
    ) -> Result<Self> {
        let (rows, cols) = (config.image_rows, config.image_cols);
        let (gr, gc) = config.grid_size();
        let (half_rows, half_cols) = (rows / 2, cols.div_ceil(2));
        let (flow, reducer) = match (config.representation.needs_flow(), config.mode) {
            (false, _) => (None, None),
            (true, Mode::Compat) => (
                Some(Farneback::new(FarnebackParams::REFERENCE, rows, cols)?),
                Some(GridReducer::block_mean(rows, cols, BLOCK)?),
            ),
            (true, Mode::Fast) => (
                Some(Farneback::new(FAST_PARAMS, half_rows, half_cols)?),
                Some(GridReducer::upsampled_block_mean(
                    half_rows, half_cols, rows, cols, BLOCK,
                )?),
            ),
        };
        let tac = match config.representation {
            Representation::Tactile { rows: tr, cols: tc } => {
                Some((TacResizer::new(rows, cols, tr, tc)?, vec![0.0; 3 * tr * tc]))
            }
            _ => None,
        };
        let cells = gr * gc;
        Ok(Side {
            id,
            mode: config.mode,
            rows,
            cols,
            gray: vec![0; rows * cols],
            half: if config.mode == Mode::Fast {
                vec![0; half_rows * half_cols]
            } else {
                Vec::new()
            },
            flow,
            reducer,
            grid: vec![0.0; cells * 2],
            mounting: SensorMounting::REFERENCE,
            correction: None,
            hhd: operator.map(|operator| HhdStage {
                operator,
                parts: HhdParts::zeros(cells),
                scratch: HhdScratch::new(cells),
            }),
            tac,
            timing: StageTimes::default(),
        })
    }

    fn has_base(&self) -> bool {
        self.flow.as_ref().is_none_or(Farneback::has_base)
    }

    /// The gray image the flow engine takes (halved in fast mode).
    fn flow_input(&mut self, image: &RgbImage) -> &[u8] {
        rgb_to_gray(image.as_bytes(), &mut self.gray);
        match self.mode {
            Mode::Compat => &self.gray,
            Mode::Fast => {
                halve(&self.gray, self.rows, self.cols, &mut self.half);
                &self.half
            }
        }
    }

    fn set_base(&mut self, image: &RgbImage) -> Result<()> {
        image.check_size(side_image(self.id), self.rows, self.cols)?;
        if self.flow.is_none() {
            return Ok(());
        }
        let mut flow = self.flow.take();
        let result = match &mut flow {
            Some(engine) => {
                let input = self.flow_input(image);
                engine.set_base(input)
            }
            None => Ok(()),
        };
        self.flow = flow;
        result
    }

    fn process(&mut self, image: &RgbImage) -> Result<()> {
        let mut timing = StageTimes::default();
        if let Some((resizer, planes)) = &mut self.tac {
            let t = Instant::now();
            resizer.resize(image, planes)?;
            timing.tac = t.elapsed();
        }
        let mut flow = self.flow.take();
        let result = (|| -> Result<()> {
            let Some(engine) = &mut flow else {
                return Ok(());
            };
            let t = Instant::now();
            let input = self.flow_input(image);
            engine.compute(input)?;
            let t_flow = Instant::now();
            let reducer = self
                .reducer
                .as_mut()
                .ok_or(Error::Internal("flow without a grid reducer"))?;
            reducer.reduce(engine.flow(), &mut self.grid)?;
            if let Some(correction) = &mut self.correction {
                correction.apply(&mut self.grid);
            }
            let t_grid = Instant::now();
            if let Some(stage) = &mut self.hhd {
                stage
                    .operator
                    .decompose(&self.grid, &mut stage.parts, &mut stage.scratch)?;
            }
            timing.flow = t_flow - t;
            timing.grid = t_grid - t_flow;
            timing.hhd = t_grid.elapsed();
            Ok(())
        })();
        self.flow = flow;
        self.timing = timing;
        result
    }
}

fn side_image(id: SensorId) -> &'static str {
    match id {
        SensorId::Left => "left base image",
        SensorId::Right => "right base image",
    }
}

/// Halves a gray image by 2×2 averaging (rounded); an odd last column is
/// averaged with itself.
pub(super) fn halve(src: &[u8], rows: usize, cols: usize, dst: &mut [u8]) {
    let (hr, hc) = (rows / 2, cols.div_ceil(2));
    for y in 0..hr {
        let r0 = &src[2 * y * cols..(2 * y + 1) * cols];
        let r1 = &src[(2 * y + 1) * cols..(2 * y + 2) * cols];
        let out = &mut dst[y * hc..(y + 1) * hc];
        for (x, o) in out.iter_mut().enumerate() {
            let (a, b) = (2 * x, (2 * x + 1).min(cols - 1));
            let sum = u16::from(r0[a]) + u16::from(r0[b]) + u16::from(r1[a]) + u16::from(r1[b]);
            *o = ((sum + 2) / 4) as u8;
        }
    }
}
