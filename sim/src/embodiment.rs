//! A simulated embodiment that follows a [`Profile`]: latency, first-order
//! set-point tracking within the robot's limits, workspace walls, and for
//! the demonstration robot the viscous law.
//!
//! The simulation owns no clock: the world calls [`SimEmbodiment::step`]
//! with its time step and the external force on the tool.

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::profile::Profile;
use tactile::embodiment::{Capabilities, Command, Embodiment, EmbodimentState, WorkspaceBox};
use tactile::error::{Error, Result};

/// A robot in simulation.
pub struct SimEmbodiment {
    profile: Profile,
    time_s: f64,
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    /// Where the position controller is driving to.
    setpoint: Vector3<f64>,
    /// Velocity set-point (velocity-commanded robots).
    velocity_setpoint: Vector3<f64>,
    /// Commands in transit: (time they take effect, command).
    in_transit: VecDeque<(f64, Command)>,
    commands: u64,
    stops: u64,
}

impl SimEmbodiment {
    /// A robot of `profile` with its tool at `start` (default: the centre
    /// of its workspace), at rest.
    ///
    /// Errors: the profile is invalid or `start` is outside the workspace.
    pub fn new(profile: Profile, start: Option<Vector3<f64>>) -> Result<Self> {
        profile.validate()?;
        let start = start.unwrap_or_else(|| profile.robot.workspace.centre());
        if !profile.robot.workspace.contains(&start, 0.0) {
            return Err(Error::invalid(
                "start position",
                format!(
                    "{:?} is outside the {} workspace {:?}",
                    start.as_slice(),
                    profile.robot.name,
                    profile.robot.workspace
                ),
            ));
        }
        // Room for every command in flight at 16x the profile's rate (a
        // host may step faster than it said).
        let in_flight = (16.0 * profile.latency_s * profile.robot.rate_hz).ceil() as usize + 8;
        Ok(SimEmbodiment {
            time_s: 0.0,
            position: start,
            velocity: Vector3::zeros(),
            setpoint: start,
            velocity_setpoint: Vector3::zeros(),
            in_transit: VecDeque::with_capacity(in_flight),
            commands: 0,
            stops: 0,
            profile,
        })
    }

    /// The profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The position controller's set-point (students), base frame.
    pub fn setpoint(&self) -> Vector3<f64> {
        self.setpoint
    }

    /// Commands received, and stops.
    pub fn counts(&self) -> (u64, u64) {
        (self.commands, self.stops)
    }

    /// Mirrors a real robot: takes its reported position and velocity as
    /// this robot's (a kinematic twin for the simulated world around a real
    /// robot; pending commands are dropped, the real robot has them).
    pub fn follow(&mut self, position: Vector3<f64>, velocity: Vector3<f64>) {
        self.in_transit.clear();
        self.position = position;
        self.velocity = velocity;
        self.setpoint = position;
        self.velocity_setpoint = Vector3::zeros();
    }

    /// Advances the simulation by `dt` seconds with `external_force` (N,
    /// base frame) on the tool. Only the viscous robot moves under force;
    /// the position-controlled students are rigid to it.
    pub fn step(&mut self, dt: f64, external_force: &Vector3<f64>) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        self.time_s += dt;
        let ws = self.profile.robot.workspace;
        while let Some(&(due, command)) = self.in_transit.front() {
            if due > self.time_s + 1e-12 {
                break;
            }
            self.in_transit.pop_front();
            self.apply(command);
        }
        let limits = self.profile.robot.limits;
        let desired = match self.profile.viscous {
            Some(law) => {
                // m dv/dt = f − B v, per axis (semi-implicit: stable at any dt).
                Vector3::from_fn(|i, _| {
                    let (b, m) = (law.damping[i], law.mass_kg);
                    (self.velocity[i] + dt * external_force[i] / m) / (1.0 + dt * b / m)
                })
            }
            None => {
                if self.profile.robot.kind == tactile::embodiment::CommandKind::Velocity {
                    self.setpoint = ws.clamp(&(self.setpoint + self.velocity_setpoint * dt));
                }
                let tau = self.profile.lag_tau_s.max(dt);
                (self.setpoint - self.position) / tau
            }
        };
        // The robot's own limits on what it does.
        let mut dv = desired - self.velocity;
        let max_dv = limits.max_accel * dt;
        if dv.norm() > max_dv {
            dv *= max_dv / dv.norm();
        }
        let mut v = self.velocity + dv;
        if v.norm() > limits.max_speed {
            v *= limits.max_speed / v.norm();
        }
        let mut p = self.position + v * dt;
        // Walls: stop at the box, not through it.
        for i in 0..3 {
            if p[i] < ws.min[i] || p[i] > ws.max[i] {
                p[i] = p[i].clamp(ws.min[i], ws.max[i]);
                v[i] = 0.0;
            }
        }
        self.position = p;
        self.velocity = v;
    }
}

impl SimEmbodiment {
    /// A command arriving at the robot's controller.
    fn apply(&mut self, command: Command) {
        let ws = self.profile.robot.workspace;
        match command {
            Command::DeltaPose(d) => self.setpoint = ws.clamp(&(self.setpoint + d)),
            Command::Velocity(v) => self.velocity_setpoint = v,
        }
    }
}

impl Embodiment for SimEmbodiment {
    fn name(&self) -> &str {
        &self.profile.robot.name
    }

    fn workspace(&self) -> WorkspaceBox {
        self.profile.robot.workspace
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            kind: self.profile.robot.kind,
            rate_hz: self.profile.robot.rate_hz,
            limits: self.profile.robot.limits,
        }
    }

    fn state(&mut self) -> Result<EmbodimentState> {
        Ok(EmbodimentState {
            position: self.position,
            velocity: self.velocity,
            tool_to_base: self.profile.robot.tool_to_base,
            time_ns: (self.time_s * 1e9).round() as u64,
        })
    }

    fn command(&mut self, command: &Command) -> Result<()> {
        tactile::fault_injection::check(tactile::fault_injection::Stage::Embodiment);
        let (kind_ok, v) = match command {
            Command::DeltaPose(d) => (
                self.profile.robot.kind == tactile::embodiment::CommandKind::DeltaPose,
                d,
            ),
            Command::Velocity(v) => (
                self.profile.robot.kind == tactile::embodiment::CommandKind::Velocity,
                v,
            ),
        };
        if !kind_ok {
            return Err(Error::invalid(
                "command",
                format!(
                    "{command:?} for {}, which takes {:?} commands",
                    self.profile.robot.name, self.profile.robot.kind
                ),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                what: "embodiment command",
            });
        }
        if self.in_transit.len() == self.in_transit.capacity() {
            // A host stepping more than 16x the rate: the oldest command
            // takes effect early rather than being lost (a lost delta-pose
            // would lose its displacement).
            if let Some((_, oldest)) = self.in_transit.pop_front() {
                self.apply(oldest);
            }
        }
        self.in_transit
            .push_back((self.time_s + self.profile.latency_s, *command));
        self.commands += 1;
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        // A stop bypasses the transport queue (it is the robot's own
        // protective stop): hold where the tool is now.
        self.in_transit.clear();
        self.setpoint = self.position;
        self.velocity_setpoint = Vector3::zeros();
        self.stops += 1;
        Ok(())
    }
}
