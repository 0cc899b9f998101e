//! The shipped policy's recipe: what `tactile-train all` (and so `make
//! train`) runs unless told otherwise, in one place. Each figure departs
//! from the paper's for a reason measured on the qualification's full grid
//! (docs/src/training.md, "The recipe"):
//!
//! - twice the paper's 62 episodes, since 62 left the light pushes thin;
//! - a demonstrator pushing 1–10 N (the evaluation operators push 0.3–8 N;
//!   2–20 N failed the gantry and the duAro1);
//! - hand-off pauses after half the legs for 2.5 s, longer than the gel's
//!   creep after a release, so the policy sees a released object at rest
//!   (without them it read the creep as a push and drifted off the
//!   gantry's goals);
//! - no speed filter (the paper's 2 × median never shows rest or a light
//!   push);
//! - the mean of 3 nets, whose validation loss is 8–10 % below each one's.

/// A recipe's knobs (the rest are the defaults of
/// [`DemoConfig`](crate::demos::DemoConfig) and
/// [`TrainConfig`](crate::train::TrainConfig)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recipe {
    /// Demonstration episodes.
    pub episodes: usize,
    /// The demonstrator's per-leg force limit range, N.
    pub effort_n: [f64; 2],
    /// The demonstrator's pauses with the hand off: the chance after each
    /// leg and the length, s.
    pub pauses: (f64, f64),
    /// The speed filter's factor on the median (0: keep every sample).
    pub filter_factor: f32,
    /// Nets whose mean velocity is the policy.
    pub members: u64,
}

/// The recipe of `models/hhd-sfe-pt.onnx`.
pub const SHIPPED: Recipe = Recipe {
    episodes: 124,
    effort_n: [1.0, 10.0],
    pauses: (0.5, 2.5),
    filter_factor: 0.0,
    members: 3,
};
