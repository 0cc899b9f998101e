//! The six metrics of a goal-reaching trial.
//!
//! Definitions (paper §4.B.3), with the choices the paper leaves open:
//!
//! - **Success**: the final position is within 15 % of the workspace box's
//!   longest side from the goal.
//! - **Fréchet distance** to the straight start → goal line: the discrete
//!   Fréchet distance (Eiter & Mannila 1994) between the executed path's
//!   samples and the line discretised into `max(n, 2)` points evenly
//!   spaced from start to goal, both ends included (`n` = path samples,
//!   [`LINE_SAMPLES_PER_PATH_SAMPLE`] = 1), so both curves are sampled
//!   alike. Every run.
//! - **Projected RMSE**: root mean square of each path sample's distance to
//!   its projection on the start → goal segment (the projection clamped to
//!   the segment, so overshoot past the goal counts). Successful runs only.
//! - **Path inefficiency**: path length (sum of sample-to-sample distances)
//!   over the straight start → goal distance. Successful runs only; none
//!   when start and goal coincide.
//! - **Resistive force**: mean magnitude of the human's force over all
//!   samples. Every run.
//! - **Task duration**: time from the first sample to the first sample from
//!   which the path stays within the success tolerance until the end.
//!   Successful runs only.

use serde::{Deserialize, Serialize};

use tactile::embodiment::WorkspaceBox;
use tactile::error::{Error, Result};

/// Fraction of the workspace's longest side within which a trial succeeds.
pub const SUCCESS_FRACTION: f64 = 0.15;

/// Line samples per path sample in the Fréchet discretisation.
pub const LINE_SAMPLES_PER_PATH_SAMPLE: usize = 1;

/// One trial, as `tactile metrics` reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Sample times, s, increasing.
    pub t: Vec<f64>,
    /// Positions, base frame, m.
    pub path: Vec<[f64; 3]>,
    /// Where the object started, m.
    pub start: [f64; 3],
    /// Where it should go, m.
    pub goal: [f64; 3],
    /// The student's workspace box.
    pub workspace: WorkspaceBox,
    /// The human's force at each sample, N.
    pub force: Vec<[f64; 3]>,
}

/// The six metrics. `None` where a metric is defined for successful runs
/// only and the run failed (or the metric is undefined).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// Discrete Fréchet distance to the straight line, m.
    pub frechet_m: f64,
    /// Projected RMSE to the straight segment, m.
    pub rmse_m: Option<f64>,
    /// Path length over straight distance.
    pub path_inefficiency: Option<f64>,
    /// Mean |human force|, N.
    pub resistive_force_n: f64,
    /// Time to settle within the goal tolerance, s.
    pub duration_s: Option<f64>,
    /// Final position within tolerance of the goal.
    pub success: bool,
    /// The tolerance used, m.
    pub tolerance_m: f64,
    /// Final distance to the goal, m.
    pub final_error_m: f64,
}

type P3 = [f64; 3];

fn sub(a: &P3, b: &P3) -> P3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: &P3, b: &P3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn dist(a: &P3, b: &P3) -> f64 {
    let d = sub(a, b);
    dot(&d, &d).sqrt()
}

/// Discrete Fréchet distance between two polylines (Eiter & Mannila),
/// O(|p|·|q|) time, O(|q|) memory.
pub fn discrete_frechet(p: &[P3], q: &[P3]) -> f64 {
    if p.is_empty() || q.is_empty() {
        return f64::INFINITY;
    }
    let mut prev = vec![0.0f64; q.len()];
    let mut row = vec![0.0f64; q.len()];
    for (i, pi) in p.iter().enumerate() {
        for (j, qj) in q.iter().enumerate() {
            let d = dist(pi, qj);
            row[j] = match (i, j) {
                (0, 0) => d,
                (0, _) => row[j - 1].max(d),
                (_, 0) => prev[0].max(d),
                _ => prev[j].min(prev[j - 1]).min(row[j - 1]).max(d),
            };
        }
        std::mem::swap(&mut prev, &mut row);
    }
    prev[q.len() - 1]
}

impl Trajectory {
    /// Checks the shape and values.
    pub fn validate(&self) -> Result<()> {
        let n = self.path.len();
        if n < 2 {
            return Err(Error::invalid(
                "trajectory",
                format!("{n} path samples, need at least 2"),
            ));
        }
        if self.t.len() != n || self.force.len() != n {
            return Err(Error::shape(
                "trajectory",
                format!("t, path and force of one length ({n})"),
                format!("t {}, path {n}, force {}", self.t.len(), self.force.len()),
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&self.t)
            || !self.path.iter().all(|p| finite(p))
            || !self.force.iter().all(|f| finite(f))
            || !finite(&self.start)
            || !finite(&self.goal)
        {
            return Err(Error::NonFinite {
                what: "trajectory value",
            });
        }
        if let Some(k) = self.t.windows(2).position(|w| w[1] < w[0]) {
            return Err(Error::invalid(
                "trajectory t",
                format!("decreases at sample {}", k + 1),
            ));
        }
        self.workspace.validate()
    }

    /// The six metrics.
    pub fn metrics(&self) -> Result<Metrics> {
        self.validate()?;
        let n = self.path.len();
        let tolerance = SUCCESS_FRACTION * self.workspace.longest_side();
        let last = &self.path[n - 1];
        let final_error = dist(last, &self.goal);
        let success = final_error <= tolerance;
        let m = (n * LINE_SAMPLES_PER_PATH_SAMPLE).max(2);
        let line: Vec<P3> = (0..m)
            .map(|k| {
                let s = k as f64 / (m - 1) as f64;
                std::array::from_fn(|i| self.start[i] + s * (self.goal[i] - self.start[i]))
            })
            .collect();
        let frechet = discrete_frechet(&self.path, &line);
        let axis = sub(&self.goal, &self.start);
        let straight = dot(&axis, &axis).sqrt();
        let rmse = {
            let sq: f64 = self
                .path
                .iter()
                .map(|p| {
                    let s = if straight > 0.0 {
                        (dot(&sub(p, &self.start), &axis) / (straight * straight)).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let foot: P3 = std::array::from_fn(|i| self.start[i] + s * axis[i]);
                    dist(p, &foot).powi(2)
                })
                .sum();
            (sq / n as f64).sqrt()
        };
        let length: f64 = self.path.windows(2).map(|w| dist(&w[0], &w[1])).sum();
        let settled = (0..n)
            .rev()
            .take_while(|&k| dist(&self.path[k], &self.goal) <= tolerance)
            .last();
        let resistive = self.force.iter().map(|f| dot(f, f).sqrt()).sum::<f64>() / n as f64;
        Ok(Metrics {
            frechet_m: frechet,
            rmse_m: success.then_some(rmse),
            path_inefficiency: (success && straight > 0.0).then(|| length / straight),
            resistive_force_n: resistive,
            duration_s: if success {
                settled.map(|k| self.t[k] - self.t[0])
            } else {
                None
            },
            success,
            tolerance_m: tolerance,
            final_error_m: final_error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize) -> Trajectory {
        let path: Vec<P3> = (0..n)
            .map(|k| [k as f64 / (n - 1) as f64 * 0.2, 0.0, 0.0])
            .collect();
        Trajectory {
            t: (0..n).map(|k| k as f64 * 0.1).collect(),
            path,
            start: [0.0; 3],
            goal: [0.2, 0.0, 0.0],
            workspace: WorkspaceBox {
                min: [-0.5; 3],
                max: [0.5; 3],
            },
            force: vec![[3.0, 4.0, 0.0]; n],
        }
    }

    #[test]
    fn a_straight_run_to_the_goal_is_perfect() {
        let m = straight(11).metrics().unwrap();
        assert!(m.success);
        assert!(m.frechet_m < 1e-12 && m.rmse_m.unwrap() < 1e-12);
        assert!((m.path_inefficiency.unwrap() - 1.0).abs() < 1e-12);
        assert!((m.resistive_force_n - 5.0).abs() < 1e-12);
        // The tolerance is 15 % of the 1 m box: samples from x = 0.06 (the
        // fourth, t = 0.3 s) on are within 0.15 m of the goal.
        assert!((m.duration_s.unwrap() - 0.3).abs() < 1e-12, "{m:?}");
    }

    #[test]
    fn a_detour_shows_in_frechet_rmse_and_inefficiency() {
        let mut t = straight(11);
        t.path[5][1] = 0.05; // a 5 cm bump halfway
        let m = t.metrics().unwrap();
        assert!((m.frechet_m - 0.05).abs() < 1e-12, "{m:?}");
        assert!((m.rmse_m.unwrap() - (0.05f64.powi(2) / 11.0).sqrt()).abs() < 1e-12);
        assert!(m.path_inefficiency.unwrap() > 1.0);
    }

    #[test]
    fn a_miss_reports_only_the_metrics_of_every_run() {
        let mut t = straight(11);
        t.goal = [0.2, 0.4, 0.0];
        let m = t.metrics().unwrap();
        assert!(
            !m.success
                && m.rmse_m.is_none()
                && m.path_inefficiency.is_none()
                && m.duration_s.is_none()
        );
        assert!(m.frechet_m > 0.0);
    }

    #[test]
    fn bad_trajectories_are_refused() {
        let mut t = straight(3);
        t.force.pop();
        assert!(t.metrics().is_err());
        let mut t = straight(3);
        t.t[2] = 0.0;
        assert!(t.metrics().is_err());
        let mut t = straight(3);
        t.path[1][0] = f64::NAN;
        assert!(t.metrics().is_err());
        assert!(straight(2).metrics().is_ok());
    }
}
