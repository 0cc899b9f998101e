//! The `TactileCompliance` controller: tactile frames in, safe motion out.
//!
//! Two stages with their own rates, joined by a latest-value slot:
//!
//! - [`PerceptionStage`] (camera rate): synchronised frames → perception →
//!   policy → a tool-frame velocity stamped with the frames' capture time.
//! - [`CommandStage`] (the robot's rate): the newest velocity → staleness
//!   watchdog and non-finite guard → tool → base frame → [`VelocityShaper`]
//!   → a velocity or delta-pose command. Allocation-free.
//!
//! [`TactileCompliance`] holds both for single-threaded use (simulation,
//! tests); a threaded application runs each stage in its own loop and
//! shares a [`LatestValue`] between them, as [`runner`] does.

mod latest;
pub mod runner;
mod shaping;
mod telemetry;

pub use latest::{LatestValue, Published};
pub use shaping::{Hold, ShapingConfig, VelocityShaper};
pub use telemetry::{LatencyRecord, Stats, Telemetry, TelemetryReport};

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};

use crate::embodiment::{Capabilities, Command, CommandKind, Embodiment, WorkspaceBox};
use crate::error::{Error, ErrorKind, Result};
use crate::frame::SensorId;
use crate::perception::{Pipeline, PipelineConfig};
use crate::policy::Policy;
use crate::sensor::FramePair;

/// The policy's answer to one pair of frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TactileVelocity {
    /// Tool-frame velocity, m/s; `None` when perception or the policy failed.
    pub tool: Option<Vector3<f64>>,
    /// Capture time of the frames it came from, ns.
    pub capture_ns: u64,
    /// What failed, if anything.
    pub error: Option<ErrorKind>,
}

/// Perception and policy, at the camera's rate.
pub struct PerceptionStage<P> {
    pipeline: Pipeline,
    policy: P,
    perception_us: LatencyRecord,
    policy_us: LatencyRecord,
}

impl<P: Policy> PerceptionStage<P> {
    /// Builds the pipeline and checks that it produces what the policy takes.
    ///
    /// Errors: the policy's contract does not match `config`
    /// ([`ErrorKind::Model`]); the pipeline cannot be built.
    pub fn new(config: PipelineConfig, policy: P) -> Result<Self> {
        let contract = policy.contract();
        if contract.input_shape != config.tensor_shape()
            || contract.representation.name() != config.representation.name()
            || contract.preprocessing != config.mode
        {
            return Err(Error::Model {
                model: "policy".into(),
                field: "contract".into(),
                reason: format!(
                    "takes {} {:?} with {} preprocessing; the pipeline makes {} {:?} in {} mode",
                    contract.representation.name(),
                    contract.input_shape,
                    contract.preprocessing,
                    config.representation.name(),
                    config.tensor_shape(),
                    config.mode
                ),
            });
        }
        Ok(PerceptionStage {
            pipeline: Pipeline::new(config)?,
            policy,
            perception_us: LatencyRecord::new(4096),
            policy_us: LatencyRecord::new(4096),
        })
    }

    /// Takes `base` as the undeformed pair (tare; call again to re-tare).
    pub fn tare(&mut self, base: &FramePair) -> Result<()> {
        self.pipeline.set_base(SensorId::Left, &base.left.image)?;
        self.pipeline.set_base(SensorId::Right, &base.right.image)
    }

    /// Runs perception and the policy on `pair`. Failures become a
    /// velocity-less answer (the command stage then ramps to zero).
    pub fn run(&mut self, pair: &FramePair) -> TactileVelocity {
        let capture_ns = pair.left.capture_ns.max(pair.right.capture_ns);
        let t0 = Instant::now();
        let tensor = match self.pipeline.process(&pair.left.image, &pair.right.image) {
            Ok(t) => t,
            Err(e) => {
                return TactileVelocity {
                    tool: None,
                    capture_ns,
                    error: Some(e.kind()),
                };
            }
        };
        let t1 = Instant::now();
        let answer = self.policy.infer(tensor);
        let t2 = Instant::now();
        self.perception_us.record((t1 - t0).as_secs_f64() * 1e6);
        self.policy_us.record((t2 - t1).as_secs_f64() * 1e6);
        match answer {
            Ok(v) => TactileVelocity {
                tool: Some(Vector3::new(
                    f64::from(v[0]),
                    f64::from(v[1]),
                    f64::from(v[2]),
                )),
                capture_ns,
                error: None,
            },
            Err(e) => TactileVelocity {
                tool: None,
                capture_ns,
                error: Some(e.kind()),
            },
        }
    }

    /// The pipeline (its tensors of the last tick).
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// Latencies: perception, policy.
    pub fn latencies(&self) -> (&LatencyRecord, &LatencyRecord) {
        (&self.perception_us, &self.policy_us)
    }
}

/// What one command tick did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Commanded velocity, base frame, m/s.
    pub velocity: Vector3<f64>,
    /// Commanded position after this tick, base frame, m.
    pub position: Vector3<f64>,
    /// Why the velocity is being held at zero, if it is.
    pub hold: Hold,
    /// Whether this tick sent the embodiment a stop.
    pub stopped_robot: bool,
}

/// Shaping and commanding, at the robot's rate.
pub struct CommandStage {
    shaper: VelocityShaper,
    capabilities: Capabilities,
    workspace: WorkspaceBox,
    tool_to_base: Rotation3<f64>,
    position: Vector3<f64>,
    stop_requested: bool,
    /// The robot has been sent a stop for the current hold.
    robot_stopped: bool,
    command_us: LatencyRecord,
    ticks: u64,
}

impl CommandStage {
    /// A command stage for `embodiment`, starting from where it is.
    pub fn new(shaping: ShapingConfig, embodiment: &mut dyn Embodiment) -> Result<Self> {
        let capabilities = embodiment.capabilities();
        if !(capabilities.rate_hz.is_finite() && capabilities.rate_hz > 0.0) {
            return Err(Error::invalid(
                "command rate",
                format!("{} Hz", capabilities.rate_hz),
            ));
        }
        let state = embodiment.state()?;
        Ok(CommandStage {
            shaper: VelocityShaper::new(shaping, &capabilities.limits)?,
            workspace: embodiment.workspace(),
            tool_to_base: state.tool_to_base,
            position: state.position,
            capabilities,
            stop_requested: false,
            robot_stopped: false,
            command_us: LatencyRecord::new(4096),
            ticks: 0,
        })
    }

    /// The command period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.capabilities.rate_hz
    }

    /// The shaper (its limits and state).
    pub fn shaper(&self) -> &VelocityShaper {
        &self.shaper
    }

    /// Ticks run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Latency of the command step.
    pub fn latency(&self) -> &LatencyRecord {
        &self.command_us
    }

    /// Takes `position` as the commanded position (a host that owns the
    /// robot's loop tells the stage where the robot is before the first
    /// step, or after moving it by other means).
    pub fn sync_position(&mut self, position: Vector3<f64>) {
        self.position = position;
    }

    /// Asks for a stop: the robot is stopped at once and stays stopped
    /// until [`CommandStage::resume`].
    pub fn stop(&mut self, embodiment: &mut dyn Embodiment) -> Result<()> {
        self.stop_requested = true;
        self.shaper.reset();
        self.robot_stopped = true;
        let result = embodiment.stop();
        if let Ok(state) = embodiment.state() {
            self.position = state.position;
        }
        result
    }

    /// Clears a requested stop.
    pub fn resume(&mut self, embodiment: &mut dyn Embodiment) -> Result<()> {
        self.stop_requested = false;
        self.robot_stopped = false;
        self.position = embodiment.state()?.position;
        Ok(())
    }

    /// One tick at time `now_ns` (the clock of the frames' timestamps) with
    /// the newest policy answer.
    ///
    /// Errors: the embodiment refused the command; the robot is then
    /// sent a stop before the error is returned.
    pub fn step(
        &mut self,
        latest: Option<Published<TactileVelocity>>,
        now_ns: u64,
        embodiment: &mut dyn Embodiment,
    ) -> Result<StepReport> {
        let t0 = Instant::now();
        let stale_ns = (self.shaper.config().stale_after_s * 1e9) as u64;
        let (target, hold) = if self.stop_requested {
            (None, Hold::Stopped)
        } else {
            match latest {
                None => (None, Hold::Stale),
                Some(p) if now_ns.saturating_sub(p.value.capture_ns) > stale_ns => {
                    (None, Hold::Stale)
                }
                Some(p) => match p.value.tool {
                    Some(v) if v.iter().all(|x| x.is_finite()) => {
                        (Some(self.tool_to_base * v), Hold::None)
                    }
                    _ => (None, Hold::Fault),
                },
            }
        };
        if hold == Hold::None {
            self.robot_stopped = false;
        }
        let dt = self.period_s();
        let v = self
            .shaper
            .step(target, dt, &self.position, &self.workspace);
        let mut stopped_robot = false;
        let sent = if hold != Hold::None && v == Vector3::zeros() {
            if !self.robot_stopped {
                // Ramped down: hold the robot where it is.
                self.robot_stopped = true;
                stopped_robot = true;
                let r = embodiment.stop();
                if let Ok(state) = embodiment.state() {
                    self.position = state.position;
                }
                r
            } else {
                Ok(())
            }
        } else {
            let command = match self.capabilities.kind {
                CommandKind::Velocity => Command::Velocity(v),
                CommandKind::DeltaPose => Command::DeltaPose(v * dt),
            };
            self.position += v * dt;
            embodiment.command(&command)
        };
        if let Err(e) = sent {
            self.shaper.reset();
            let _ = embodiment.stop();
            return Err(e);
        }
        self.ticks += 1;
        self.command_us.record(t0.elapsed().as_secs_f64() * 1e6);
        Ok(StepReport {
            velocity: v,
            position: self.position,
            hold,
            stopped_robot,
        })
    }
}

/// Both stages and the slot between them, for single-threaded use.
pub struct TactileCompliance<P> {
    /// Perception and policy.
    pub perception: PerceptionStage<P>,
    /// Shaping and commanding.
    pub command: CommandStage,
    latest: LatestValue<TactileVelocity>,
}

impl<P: Policy> TactileCompliance<P> {
    /// A controller for `embodiment` with a pipeline of `pipeline` config.
    pub fn new(
        pipeline: PipelineConfig,
        policy: P,
        shaping: ShapingConfig,
        embodiment: &mut dyn Embodiment,
    ) -> Result<Self> {
        Ok(TactileCompliance {
            perception: PerceptionStage::new(pipeline, policy)?,
            command: CommandStage::new(shaping, embodiment)?,
            latest: LatestValue::new(),
        })
    }

    /// Tares the perception on `base`.
    pub fn tare(&mut self, base: &FramePair) -> Result<()> {
        self.perception.tare(base)
    }

    /// Runs perception and the policy on a new pair and publishes the answer.
    pub fn perceive(&mut self, pair: &FramePair) -> TactileVelocity {
        let answer = self.perception.run(pair);
        self.latest.publish(answer);
        answer
    }

    /// One command tick with the newest answer.
    pub fn command_step(
        &mut self,
        now_ns: u64,
        embodiment: &mut dyn Embodiment,
    ) -> Result<StepReport> {
        self.command.step(self.latest.latest(), now_ns, embodiment)
    }

    /// Latencies of every stage.
    pub fn telemetry(&self) -> TelemetryReport {
        let (perception, policy) = self.perception.latencies();
        TelemetryReport {
            perception: perception.stats(),
            policy: policy.stats(),
            command: self.command.latency().stats(),
        }
    }
}
