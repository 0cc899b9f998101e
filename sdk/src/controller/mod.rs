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

mod flight;
mod latest;
pub mod runner;
mod shaping;
mod telemetry;

pub use flight::{FlightLog, FlightRecord, Sent};
pub use latest::{LatestValue, Published};
pub use shaping::{Hold, ShapingConfig, VelocityShaper};
pub use telemetry::{LatencyRecord, Stats, Telemetry, TelemetryReport};

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};

use crate::embodiment::{Capabilities, Command, CommandKind, Embodiment, WorkspaceBox};
use crate::error::{Error, ErrorKind, Result};
use crate::frame::SensorId;
use crate::perception::{Pipeline, PipelineConfig, SensorMounting};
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
        // The image size first: a model trained on other images can have
        // the same grid (310x427 and 320x427 both give 13x18).
        let sensors = [config.image_rows, config.image_cols];
        if contract.image_size != sensors {
            return Err(Error::Model {
                model: "policy".into(),
                field: crate::policy::IMAGE_SIZE_KEY.into(),
                reason: format!(
                    "the model was trained on {}x{} images but the pipeline takes {}x{}",
                    contract.image_size[0], contract.image_size[1], sensors[0], sensors[1]
                ),
            });
        }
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

    /// Sets how the two sensors (left, right) are mounted: each one's shear
    /// field is corrected to the reference mounting before the policy
    /// ([`Pipeline::set_mounting`]). Call before running; the calibration
    /// (`tactile calibrate`) measures these.
    ///
    /// Errors: an impossible mounting; the pipeline is left as it was.
    pub fn set_mounting(&mut self, mounting: &[SensorMounting; 2]) -> Result<()> {
        for m in mounting {
            m.validate()?;
        }
        for (id, m) in SensorId::BOTH.into_iter().zip(mounting) {
            self.pipeline.set_mounting(id, m)?;
        }
        Ok(())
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
    /// The interval this tick integrated over, s: the measured time since
    /// the tick before, or the nominal period on a fresh start.
    pub interval_s: f64,
}

/// The flight log keeps this many seconds of steps at this many times the
/// configured rate (a host may step faster than it said).
const FLIGHT_LOG_SECONDS: f64 = 2.5;
const FLIGHT_LOG_RATE_FACTOR: f64 = 4.0;

/// Shaping and commanding, at the robot's rate.
///
/// Time is measured, not assumed: each tick integrates over the interval
/// since the tick before (a tick after more than
/// [`ShapingConfig::max_step_interval_s`] is a fresh start from the
/// reported position), so the limits hold per second of real time whatever
/// the host's calling pattern. Every tick reads the robot's state: a
/// velocity robot's walls and box guard act on its reported position; a
/// delta-pose robot's commanded set-point must stay within
/// [`ShapingConfig::max_tracking_error_m`] of it.
pub struct CommandStage {
    shaper: VelocityShaper,
    capabilities: Capabilities,
    workspace: WorkspaceBox,
    tool_to_base: Rotation3<f64>,
    /// The commanded position (delta-pose: the set-point).
    position: Vector3<f64>,
    /// A hold that stays until [`CommandStage::resume`].
    latched: Option<Hold>,
    /// The robot has been sent a stop for the current hold.
    robot_stopped: bool,
    /// Time of the tick before, the host's clock.
    last_now_ns: Option<u64>,
    /// Newest answer seen: sequence number and its frames' capture time.
    last_seq: u64,
    last_capture_ns: u64,
    flight: FlightLog,
    fault_log: FlightLog,
    fault_hold: Option<Hold>,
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
        let slots = (FLIGHT_LOG_SECONDS * FLIGHT_LOG_RATE_FACTOR * capabilities.rate_hz)
            .ceil()
            .clamp(256.0, 65_536.0) as usize;
        Ok(CommandStage {
            shaper: VelocityShaper::new(shaping, &capabilities.limits)?,
            workspace: embodiment.workspace(),
            tool_to_base: state.tool_to_base,
            position: state.position,
            capabilities,
            latched: None,
            robot_stopped: false,
            last_now_ns: None,
            last_seq: 0,
            last_capture_ns: 0,
            flight: FlightLog::new(slots),
            fault_log: FlightLog::new(slots),
            fault_hold: None,
            command_us: LatencyRecord::new(4096),
            ticks: 0,
        })
    }

    /// The nominal command period, s.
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

    /// The last steps, oldest first (at least 2.5 s at four times the
    /// configured rate).
    pub fn flight_log(&self) -> &FlightLog {
        &self.flight
    }

    /// The flight log as it was when a fault last stopped the robot (a
    /// hold other than a requested stop, or an error), and that hold
    /// (`Hold::None` for an error). Kept until the next fault.
    pub fn fault_log(&self) -> Option<(Hold, &FlightLog)> {
        self.fault_hold.map(|h| (h, &self.fault_log))
    }

    /// Freezes the flight log as the log of a fault (hold `None`: an
    /// error), for a loop that ends on an error outside [`CommandStage::step`]
    /// (a robot state read after the tick failed, a thread died): call it
    /// after the stop, so the log ends with the stop.
    pub fn freeze_fault_log(&mut self) {
        self.fault_log.copy_from(&self.flight);
        self.fault_hold = Some(Hold::None);
    }

    /// The hold that stays until [`CommandStage::resume`], if any.
    pub fn latched(&self) -> Option<Hold> {
        self.latched
    }

    /// Takes `position` as the commanded position (a host that moved the
    /// robot by other means). The next tick starts afresh from the
    /// robot's reported position anyway.
    pub fn sync_position(&mut self, position: Vector3<f64>) {
        self.position = position;
        self.last_now_ns = None;
    }

    /// Asks for a stop: the robot is stopped at once and stays stopped
    /// until [`CommandStage::resume`].
    ///
    /// The flight log records it as a step at the last step's time.
    pub fn stop(&mut self, embodiment: &mut dyn Embodiment) -> Result<()> {
        self.latched = Some(Hold::Stopped);
        let result = self.halt(embodiment);
        let reported = embodiment.state().map(|s| s.position.into());
        self.flight.push(FlightRecord {
            now_ns: self.last_now_ns.unwrap_or(0),
            sent: Sent::Stop,
            hold: Hold::Stopped,
            commanded_position: self.position.into(),
            reported_position: reported.unwrap_or(self.position.into()),
            ..FlightRecord::EMPTY
        });
        result
    }

    /// Clears a requested stop or a latched fault; the next tick starts
    /// afresh from the robot's reported position.
    pub fn resume(&mut self, embodiment: &mut dyn Embodiment) -> Result<()> {
        self.position = embodiment.state()?.position;
        self.latched = None;
        self.robot_stopped = false;
        self.last_now_ns = None;
        self.last_seq = 0;
        self.last_capture_ns = 0;
        Ok(())
    }

    /// Sends a stop, forgets motion, takes the reported position.
    fn halt(&mut self, embodiment: &mut dyn Embodiment) -> Result<()> {
        self.shaper.reset();
        self.robot_stopped = true;
        let result = embodiment.stop();
        if let Ok(state) = embodiment.state() {
            self.position = state.position;
        }
        result
    }

    fn latch(&mut self, hold: Hold) {
        if self.latched.is_none() {
            self.latched = Some(hold);
        }
    }

    /// One tick at time `now_ns` with the newest policy answer. `now_ns`
    /// is on the clock of the frames' capture times (the host's monotonic
    /// clock): a capture after `now_ns` (beyond the tolerance) or before
    /// the previous answer's is [`Hold::Clock`].
    ///
    /// Errors: the embodiment's state cannot be read or it refused the
    /// command; the robot is then sent a stop before the error is
    /// returned (and the flight log is frozen, see
    /// [`CommandStage::fault_log`]).
    pub fn step(
        &mut self,
        latest: Option<Published<TactileVelocity>>,
        now_ns: u64,
        embodiment: &mut dyn Embodiment,
    ) -> Result<StepReport> {
        let t0 = Instant::now();
        crate::fault_injection::check(crate::fault_injection::Stage::Shaping);
        let mut record = FlightRecord {
            now_ns,
            ..FlightRecord::EMPTY
        };
        let result = self.tick(latest, now_ns, embodiment, &mut record);
        let step_us = t0.elapsed().as_secs_f64() * 1e6;
        record.step_us = step_us;
        self.flight.push(record);
        // A fault: an error, or a hold that stopped the robot, other than a
        // requested stop or the wait for a first answer.
        let fault = match &result {
            Err(_) => Some(Hold::None),
            Ok(r) if r.stopped_robot && r.hold != Hold::Stopped && self.last_seq != 0 => {
                Some(r.hold)
            }
            Ok(_) => None,
        };
        if fault.is_some() {
            self.fault_log.copy_from(&self.flight);
            self.fault_hold = fault;
        }
        if result.is_ok() {
            self.ticks += 1;
            self.command_us.record(step_us);
        }
        result
    }

    fn tick(
        &mut self,
        latest: Option<Published<TactileVelocity>>,
        now_ns: u64,
        embodiment: &mut dyn Embodiment,
        record: &mut FlightRecord,
    ) -> Result<StepReport> {
        let state = match embodiment.state() {
            Ok(state) => state,
            Err(e) => {
                let _ = self.halt(embodiment);
                record.sent = Sent::Stop;
                return Err(e);
            }
        };
        record.reported_position = state.position.into();
        let config = *self.shaper.config();
        let kind = self.capabilities.kind;
        // The measured interval; a first tick or one after a long gap is
        // a fresh start from where the robot is.
        let (dt, fresh) = match self.last_now_ns {
            None => (self.period_s(), true),
            Some(last) if now_ns < last => {
                self.latch(Hold::Clock);
                (0.0, false)
            }
            Some(last) => {
                let gap = (now_ns - last) as f64 * 1e-9;
                if gap > config.max_step_interval_s {
                    (self.period_s(), true)
                } else {
                    (gap, false)
                }
            }
        };
        self.last_now_ns = Some(self.last_now_ns.map_or(now_ns, |l| l.max(now_ns)));
        record.interval_s = dt;
        if fresh {
            self.position = state.position;
            self.shaper.restart(match kind {
                CommandKind::Velocity => state.velocity,
                CommandKind::DeltaPose => Vector3::zeros(),
            });
        }
        // Where the robot's set-point is now. A velocity robot held the
        // last tick's velocity over the interval just measured (its
        // reported position trails that by its own lag, so the walls act on
        // this one, which leads); a delta-pose robot's is the sum of the
        // displacements sent. A stopped robot holds its set-point where it
        // is. Either is checked against the reported position.
        if self.robot_stopped {
            self.position = state.position;
        } else {
            if kind == CommandKind::Velocity && !fresh {
                self.position += self.shaper.velocity() * dt;
            }
            if (self.position - state.position).norm() > config.max_tracking_error_m {
                self.latch(Hold::Diverged);
            }
        }
        // One clock: frames are never from the future, never go back.
        let tolerance_ns = (config.clock_tolerance_s * 1e9) as u64;
        if let Some(p) = latest {
            if p.seq != self.last_seq {
                if self.last_seq != 0 && p.value.capture_ns < self.last_capture_ns {
                    self.latch(Hold::Clock);
                }
                self.last_seq = p.seq;
                self.last_capture_ns = self.last_capture_ns.max(p.value.capture_ns);
            }
            if p.value.capture_ns > now_ns.saturating_add(tolerance_ns) {
                self.latch(Hold::Clock);
            }
            record.answer_seq = p.seq;
            record.capture_ns = p.value.capture_ns;
            record.policy_tool = p.value.tool.map(Into::into);
        }
        if let Some(hold) = self.latched {
            // Stop at once; hold until resumed.
            let stopped_robot = !self.robot_stopped;
            if stopped_robot {
                record.sent = Sent::Stop;
                self.halt(embodiment)?;
            }
            record.hold = hold;
            record.commanded_position = self.position.into();
            return Ok(StepReport {
                velocity: Vector3::zeros(),
                position: self.position,
                hold,
                stopped_robot,
                interval_s: dt,
            });
        }
        let stale_ns = (config.stale_after_s * 1e9) as u64;
        let (target, hold) = match latest {
            None => (None, Hold::Stale),
            Some(p) if now_ns.saturating_sub(p.value.capture_ns) > stale_ns => (None, Hold::Stale),
            Some(p) => match p.value.tool {
                Some(v) if v.iter().all(|x| x.is_finite()) => {
                    (Some(self.tool_to_base * v), Hold::None)
                }
                _ => (None, Hold::Fault),
            },
        };
        if hold == Hold::None {
            self.robot_stopped = false;
        }
        let v = self
            .shaper
            .step(target, dt, &self.position, &self.workspace);
        let mut stopped_robot = false;
        let sent = if hold != Hold::None && v == Vector3::zeros() {
            if !self.robot_stopped {
                // Ramped down: hold the robot where it is.
                stopped_robot = true;
                record.sent = Sent::Stop;
                self.halt(embodiment)
            } else {
                Ok(())
            }
        } else {
            let command = match kind {
                CommandKind::Velocity => Command::Velocity(v),
                CommandKind::DeltaPose => Command::DeltaPose(v * dt),
            };
            (record.sent, record.value) = match command {
                Command::Velocity(v) => (Sent::Velocity, v.into()),
                Command::DeltaPose(d) => (Sent::DeltaPose, d.into()),
            };
            if kind == CommandKind::DeltaPose {
                self.position += v * dt;
            }
            embodiment.command(&command)
        };
        *record = record.with_velocity(&v);
        record.hold = hold;
        record.commanded_position = self.position.into();
        if let Err(e) = sent {
            let _ = self.halt(embodiment);
            record.sent = Sent::Stop;
            return Err(e);
        }
        // A velocity robot's set-point after the next interval, if it is
        // as long as this one.
        let position = match kind {
            CommandKind::Velocity => self.position + v * dt,
            CommandKind::DeltaPose => self.position,
        };
        Ok(StepReport {
            velocity: v,
            position,
            hold,
            stopped_robot,
            interval_s: dt,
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
