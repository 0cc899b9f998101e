//! Evaluation of goal-reaching trials: the six metrics of the paper
//! (section 4.B.3, DESIGN.md §4).

mod metrics;

pub use metrics::{
    LINE_SAMPLES_PER_PATH_SAMPLE, Metrics, SUCCESS_FRACTION, Trajectory, discrete_frechet,
};
