//! The human who holds the other end of the object.

use std::collections::VecDeque;

use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// How the operator pushes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Operator {
    /// A constant force, tool frame, N (a calibrated test push).
    Push {
        /// The force.
        force_tool: Vector3<f64>,
    },
    /// A person guiding the object to a goal.
    Goal(GoalSeeking),
}

/// A person guiding towards a goal: a spring-damper on what they saw a
/// reaction time ago, bounded, with a wandering hand, who lets go close
/// to the goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalSeeking {
    /// Where they want the object, base frame, m.
    pub goal: Vector3<f64>,
    /// Push per metre of remaining distance, N/m.
    pub stiffness_n_per_m: f64,
    /// Holding back per m/s of speed, N·s/m.
    pub damping_n_s_per_m: f64,
    /// The most they push, N.
    pub max_force_n: f64,
    /// Reaction time, s.
    pub reaction_delay_s: f64,
    /// Standard deviation of the hand's wander, N (low-passed at 0.2 s).
    pub noise_n: f64,
    /// They let go once they see the object this close to the goal, m.
    pub release_radius_m: f64,
}

impl GoalSeeking {
    /// A typical person guiding to `goal`: 60 N/m, 15 N·s/m, at most 8 N,
    /// 150 ms reaction, 0.3 N of wander, letting go within 1 cm.
    pub fn towards(goal: Vector3<f64>) -> Self {
        GoalSeeking {
            goal,
            stiffness_n_per_m: 60.0,
            damping_n_s_per_m: 15.0,
            max_force_n: 8.0,
            reaction_delay_s: 0.15,
            noise_n: 0.3,
            release_radius_m: 0.01,
        }
    }
}

/// The operator's state through a run.
pub(super) struct OperatorState {
    operator: Operator,
    /// What the operator saw: (position, velocity), one per physics step.
    seen: VecDeque<(Vector3<f64>, Vector3<f64>)>,
    delay_steps: usize,
    wander: Vector3<f64>,
    rng: ChaCha8Rng,
    released: bool,
}

impl OperatorState {
    pub(super) fn new(operator: Operator, dt: f64, seed: u64) -> Self {
        let delay_steps = match operator {
            Operator::Goal(g) => (g.reaction_delay_s / dt).round().max(0.0) as usize,
            Operator::Push { .. } => 0,
        };
        OperatorState {
            operator,
            seen: VecDeque::with_capacity(delay_steps + 1),
            delay_steps,
            wander: Vector3::zeros(),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0b5e_55ed),
            released: false,
        }
    }

    pub(super) fn released(&self) -> bool {
        self.released
    }

    /// The force on the object this step, base frame, N.
    pub(super) fn force(
        &mut self,
        dt: f64,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
        tool_to_base: &Rotation3<f64>,
    ) -> Vector3<f64> {
        match self.operator {
            Operator::Push { force_tool } => tool_to_base * force_tool,
            Operator::Goal(g) => {
                if self.seen.len() == self.delay_steps + 1 {
                    self.seen.pop_front();
                }
                self.seen.push_back((*position, *velocity));
                let (p, v) = self.seen.front().copied().unwrap_or((*position, *velocity));
                let to_goal = g.goal - p;
                if to_goal.norm() < g.release_radius_m {
                    self.released = true;
                }
                if self.released {
                    return Vector3::zeros();
                }
                // Low-passed Gaussian wander (Ornstein-Uhlenbeck, 0.2 s).
                let tau = 0.2;
                let k = (dt / tau).min(1.0);
                let gain = g.noise_n * (2.0 * k).sqrt();
                let mut normal = || -> f64 { StandardNormal.sample(&mut self.rng) };
                self.wander =
                    self.wander * (1.0 - k) + Vector3::new(normal(), normal(), normal()) * gain;
                let mut f = to_goal * g.stiffness_n_per_m - v * g.damping_n_s_per_m + self.wander;
                if f.norm() > g.max_force_n {
                    f *= g.max_force_n / f.norm();
                }
                f
            }
        }
    }
}
