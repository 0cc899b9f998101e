//! Velocity shaping: what the policy asks for becomes what the robot may do.
//!
//! Per command tick: the non-finite guard and the staleness watchdog pick
//! the target (the policy's velocity, or zero), a smooth deadband removes
//! sensor noise around rest, the speed limit caps it, the workspace brake
//! lowers it so that the tool can stop before each wall, and a jerk- and
//! acceleration-limited tracker moves the commanded velocity towards it.
//! A last guard keeps the next commanded position inside the box whatever
//! happened before. Allocation-free; a few hundred nanoseconds.

use nalgebra::Vector3;

use crate::embodiment::{Limits, WorkspaceBox};
use crate::error::{Error, Result};

/// Below this distance from its goal the tracked velocity lands on it, m/s.
const SNAP_MPS: f64 = 1e-9;

/// Settings of the shaper.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ShapingConfig {
    /// Speeds below this are treated as rest, m/s (subtracted above it, so
    /// the response stays continuous).
    pub deadband_mps: f64,
    /// Limits in normal operation (the tighter of these and the robot's
    /// apply).
    pub limits: Limits,
    /// A policy velocity older than this (from the frames' capture time) is
    /// stale: the shaper ramps to zero, s.
    pub stale_after_s: f64,
    /// Distance kept from the workspace walls, m.
    pub wall_margin_m: f64,
    /// A frame captured later than the step's time by more than this is a
    /// clock fault ([`Hold::Clock`]), s. It only absorbs the race between a
    /// host reading its clock and the perception side publishing.
    pub clock_tolerance_s: f64,
    /// A delta-pose robot reported farther than this from the commanded
    /// set-point is a fault ([`Hold::Diverged`]): the robot is not where
    /// the controller's walls and box guard think, m.
    pub max_tracking_error_m: f64,
    /// A step this long after the one before is a fresh start (it moves by
    /// one nominal period from the reported position, never by the gap), s.
    pub max_step_interval_s: f64,
}

impl Default for ShapingConfig {
    fn default() -> Self {
        ShapingConfig {
            deadband_mps: 0.003,
            // Guided-motion comfort limits: 0.15 m/s is below the 0.25 m/s
            // collaborative speed; the acceleration and jerk keep the motion
            // smooth under a hand.
            limits: Limits {
                max_speed: 0.15,
                max_accel: 1.0,
                max_jerk: 100.0,
            },
            // A 30 Hz stream's newest answer is up to a frame period (33 ms)
            // plus the capture-to-answer latency old: 60 ms leaves 27 ms for
            // transport, perception and the policy (compat mode takes 16 ms
            // of that). A stream that stops is noticed at the first command
            // tick after 60 ms and braked at the robot's own limits: at
            // 100 Hz that is zero within about 90 ms; a 20 Hz robot that
            // needs two ticks to brake takes up to 60 + 2 x 50 = 160 ms.
            stale_after_s: 0.06,
            wall_margin_m: 0.002,
            clock_tolerance_s: 0.01,
            // The slowest built-in robot (gantry3d: 50 ms latency, 60 ms lag)
            // trails its set-point by (0.05 + 0.06) s x 0.15 m/s = 17 mm at
            // the operating speed limit: 50 mm is 3x that.
            max_tracking_error_m: 0.05,
            // Four periods of the slowest built-in robot (20 Hz), and more
            // than 0.1x the rate of a 100 Hz one.
            max_step_interval_s: 0.2,
        }
    }
}

impl ShapingConfig {
    /// Checks the numbers.
    pub fn validate(&self) -> Result<()> {
        self.limits.validate("shaping limits")?;
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(self.deadband_mps)
            && ok(self.wall_margin_m)
            && ok(self.clock_tolerance_s)
            && positive(self.stale_after_s)
            && positive(self.max_tracking_error_m)
            && positive(self.max_step_interval_s))
        {
            return Err(Error::invalid(
                "shaping config",
                format!(
                    "deadband {} m/s, margin {} m, clock tolerance {} s: need >= 0; \
                     stale after {} s, tracking error {} m, step interval {} s: need > 0",
                    self.deadband_mps,
                    self.wall_margin_m,
                    self.clock_tolerance_s,
                    self.stale_after_s,
                    self.max_tracking_error_m,
                    self.max_step_interval_s
                ),
            ));
        }
        Ok(())
    }
}

/// Why the shaper is driving to zero, if it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Hold {
    /// Following the policy.
    None,
    /// No fresh policy velocity (frames stopped or lag).
    Stale,
    /// The policy gave a non-finite velocity or failed.
    Fault,
    /// Stopped on request; stays stopped until resumed.
    Stopped,
    /// A frame's capture time was after the step's time (beyond the
    /// tolerance) or before the previous frame's: the two sides are not on
    /// one clock. Stopped at once; stays stopped until resumed.
    Clock,
    /// The robot reported a position too far from the commanded one (it
    /// did not follow, or moved by other means). Stopped at once; stays
    /// stopped until resumed.
    Diverged,
}

impl Hold {
    /// Whether this hold stops the robot at once and stays until resumed.
    pub fn latches(self) -> bool {
        matches!(self, Hold::Stopped | Hold::Clock | Hold::Diverged)
    }
}

/// The shaper's state between ticks.
#[derive(Debug, Clone)]
pub struct VelocityShaper {
    config: ShapingConfig,
    /// Normal-operation limits (config ∧ robot).
    limits: Limits,
    /// Stopping limits: the robot's own (a stop may use all it has).
    stop_limits: Limits,
    velocity: Vector3<f64>,
    accel: Vector3<f64>,
    wall_guard_hits: u64,
}

impl VelocityShaper {
    /// A shaper for a robot with `robot` limits.
    pub fn new(config: ShapingConfig, robot: &Limits) -> Result<Self> {
        config.validate()?;
        robot.validate("robot limits")?;
        Ok(VelocityShaper {
            limits: config.limits.min(robot),
            stop_limits: *robot,
            config,
            velocity: Vector3::zeros(),
            accel: Vector3::zeros(),
            wall_guard_hits: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ShapingConfig {
        &self.config
    }

    /// The limits of normal operation.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The last commanded velocity, base frame.
    pub fn velocity(&self) -> Vector3<f64> {
        self.velocity
    }

    /// Times the last-resort wall guard had to cut the velocity.
    pub fn wall_guard_hits(&self) -> u64 {
        self.wall_guard_hits
    }

    /// Forgets motion (after an embodiment stop, or at start).
    pub fn reset(&mut self) {
        self.restart(Vector3::zeros());
    }

    /// Starts again from the robot moving at `velocity` (its measured
    /// velocity, capped at the speed limit) with no acceleration.
    pub fn restart(&mut self, velocity: Vector3<f64>) {
        let speed = velocity.norm();
        self.velocity = if !velocity.iter().all(|v| v.is_finite()) {
            Vector3::zeros()
        } else if speed > self.stop_limits.max_speed {
            velocity * (self.stop_limits.max_speed / speed)
        } else {
            velocity
        };
        self.accel = Vector3::zeros();
    }

    /// One tick of `dt` seconds. `target` is the policy's velocity in the
    /// base frame, or `None` to ramp to zero (stale, fault, stop);
    /// `position` is the commanded position the velocity starts from.
    /// Returns the velocity to command.
    pub fn step(
        &mut self,
        target: Option<Vector3<f64>>,
        dt: f64,
        position: &Vector3<f64>,
        workspace: &WorkspaceBox,
    ) -> Vector3<f64> {
        if !(dt.is_finite() && dt > 0.0) {
            return self.velocity;
        }
        let (limits, mut goal) = match target.filter(|t| t.iter().all(|v| v.is_finite())) {
            Some(t) => (self.limits, self.deadband(t)),
            None => (self.stop_limits, Vector3::zeros()),
        };
        if goal.norm() > limits.max_speed {
            goal *= limits.max_speed / goal.norm();
        }
        // The tracker's state stays within the limits it now works to: a
        // hold brakes at the robot's own, larger ones, and that braking
        // acceleration kept once the normal limits return would carry the
        // velocity past zero, against the policy.
        let a = self.accel.norm();
        if a > limits.max_accel {
            self.accel *= limits.max_accel / a;
        }
        self.brake_for_walls(&mut goal, position, workspace, &limits);
        let mut v = self.track(goal, dt, &limits);
        // Last resort: never command a position outside the box.
        for i in 0..3 {
            let next = position[i] + v[i] * dt;
            if next > workspace.max[i] || next < workspace.min[i] {
                v[i] = (next.clamp(workspace.min[i], workspace.max[i]) - position[i]) / dt;
                self.wall_guard_hits += 1;
            }
        }
        // At rest the acceleration is zero. A hold brakes at the robot's
        // own limits and lands with their braking acceleration; kept as the
        // tracker's state, that started the next motion backwards.
        self.accel = if v == Vector3::zeros() {
            Vector3::zeros()
        } else {
            (v - self.velocity) / dt
        };
        self.velocity = v;
        v
    }

    fn deadband(&self, t: Vector3<f64>) -> Vector3<f64> {
        let speed = t.norm();
        if speed <= self.config.deadband_mps {
            Vector3::zeros()
        } else {
            t * ((speed - self.config.deadband_mps) / speed)
        }
    }

    /// Caps each component moving towards a wall at the speed from which
    /// the tool can still stop before it, at half the acceleration limit.
    fn brake_for_walls(
        &self,
        goal: &mut Vector3<f64>,
        p: &Vector3<f64>,
        ws: &WorkspaceBox,
        limits: &Limits,
    ) {
        let decel = 0.5 * limits.max_accel;
        // Distance the jerk-limited tracker needs to start braking.
        let lag = self.velocity.norm() * limits.max_accel / limits.max_jerk;
        for i in 0..3 {
            let room = if goal[i] > 0.0 {
                ws.max[i] - self.config.wall_margin_m - p[i]
            } else {
                p[i] - (ws.min[i] + self.config.wall_margin_m)
            };
            let allowed = (2.0 * decel * (room - lag).max(0.0)).sqrt();
            goal[i] = goal[i].clamp(-allowed, allowed);
        }
    }

    /// Moves the velocity towards `goal` with bounded acceleration and
    /// jerk, easing the acceleration off in time not to overshoot.
    fn track(&mut self, goal: Vector3<f64>, dt: f64, limits: &Limits) -> Vector3<f64> {
        let dv = goal - self.velocity;
        let gap = dv.norm();
        // Acceleration that can still be brought to zero by jerk before the
        // goal is reached: a²/(2j) ≤ |dv|.
        let cap = limits.max_accel.min((2.0 * limits.max_jerk * gap).sqrt());
        let mut want = if gap > 0.0 { dv / dt } else { Vector3::zeros() };
        if want.norm() > cap {
            want *= cap / want.norm();
        }
        let mut da = want - self.accel;
        let max_da = limits.max_jerk * dt;
        if da.norm() > max_da {
            da *= max_da / da.norm();
        }
        let mut a = self.accel + da;
        if a.norm() > limits.max_accel {
            a *= limits.max_accel / a.norm();
        }
        let mut v = self.velocity + a * dt;
        if v.norm() > limits.max_speed {
            v *= limits.max_speed / v.norm();
        }
        // The easing converges geometrically and would leave rounding
        // residue (1e-19 m/s and below) for ever: land on the goal once
        // within a nanometre per second, so a stop is an exact zero.
        if (goal - v).norm() < SNAP_MPS {
            v = goal;
        }
        v
    }
}
