//! Profiles of the paper's robots for the simulated embodiment.
//!
//! The four student robots are position-controlled: they take delta-pose
//! set-point corrections at their own rate, after a transport latency, and
//! track the set-point with a first-order lag within their limits. The
//! demonstration robot (`lbr_med_viscous`) runs the viscous law f = −B v as
//! a mass-damper and is moved by the human's force alone.
//!
//! Numbers are plausible rather than measured on the lab's robots; each is
//! written down with its source or reason in [`Profile::notes`].

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Rotation3, Vector3};

use crate::synthetic::{Grasp, Lighting};
use tactile::embodiment::{CommandKind, Limits, RobotDescription, WorkspaceBox};
use tactile::error::{Error, Result};
use tactile::perception::SensorMounting;

/// The demonstration robot's damping B, N·s/m (paper §4.A: the viscous law
/// f = −B v the policy learns to imitate). A 5 N push is then 0.17 m/s, the
/// range of the paper's demonstrations.
pub const DEMONSTRATION_DAMPING: f64 = 30.0;

/// The viscous law of the demonstration robot: `m a = f − B v`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Viscous {
    /// Diagonal damping B, N·s/m, base frame.
    pub damping: [f64; 3],
    /// Apparent Cartesian mass of the impedance controller, kg.
    pub mass_kg: f64,
}

/// One robot as the simulator models it: what a driver needs to know of it
/// (the core's [`RobotDescription`]) and what only the simulation uses.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// The robot as the controller and a real driver see it.
    pub robot: RobotDescription,
    /// From command sent to set-point changed, s.
    pub latency_s: f64,
    /// Time constant of the set-point tracking, s.
    pub lag_tau_s: f64,
    /// In-plane turn of each sensor (left, right) against the reference
    /// gripper's mounting, rad: how the fingers are fitted on this robot.
    pub sensor_turn_rad: [f64; 2],
    /// Displacement per newton of this robot's gels against the reference
    /// gel (gels are cast by hand; their stiffness varies between builds).
    pub sensor_gain: f64,
    /// How the controller corrects each sensor (left, right) to the
    /// reference mounting: what the description file's `[[sensor]]`
    /// sections say (the calibration's estimate of `sensor_turn_rad` and
    /// `sensor_gain`), not the simulated truth. The built-in profiles state
    /// the reference mounting, as an uncalibrated robot does.
    pub mounting: [SensorMounting; 2],
    /// How this robot's sensors light their gels.
    pub lighting: Lighting,
    /// How hard the gripper holds the object.
    pub grasp: Grasp,
    /// The viscous law, for the demonstration robot only.
    pub viscous: Option<Viscous>,
    /// Where the numbers come from.
    pub notes: &'static str,
}

/// Tool pointing down (tool z = −base z), tool x turned `yaw` rad about
/// base z from base x.
fn tool_down(yaw: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), PI)
}

impl Profile {
    /// Every profile's name.
    pub const NAMES: [&'static str; 5] =
        ["panda", "gantry3d", "lbr_med", "duaro1", "lbr_med_viscous"];

    /// The four student robots.
    pub const STUDENTS: [&'static str; 4] = ["panda", "gantry3d", "lbr_med", "duaro1"];

    /// The profile called `name`.
    ///
    /// Errors: no such profile ([`tactile::ErrorKind::InvalidArgument`], listing them).
    pub fn by_name(name: &str) -> Result<Profile> {
        let p = match name {
            "panda" => Profile {
                robot: RobotDescription {
                    name: "panda".into(),
                    kind: CommandKind::DeltaPose,
                    rate_hz: 100.0,
                    limits: Limits {
                        max_speed: 1.7,
                        max_accel: 13.0,
                        max_jerk: 6500.0,
                    },
                    workspace: WorkspaceBox::centred([0.45, 0.0, 0.35], [0.50, 0.60, 0.40]),
                    tool_to_base: tool_down(0.0),
                },
                latency_s: 0.010,
                lag_tau_s: 0.030,
                sensor_turn_rad: [0.0, 0.0],
                sensor_gain: 1.10,
                mounting: [SensorMounting::REFERENCE; 2],
                lighting: Lighting {
                    brightness: 1.08,
                    tint: [1.0, 0.97, 0.92],
                    gradient: [0.06, -0.1],
                },
                grasp: Grasp {
                    grip_force_n: 20.0,
                    finger_separation_m: 0.04,
                },
                viscous: None,
                notes: "Franka Emika Panda. Cartesian limits from Franka's FCI specification \
                        (1.7 m/s, 13 m/s^2, 6500 m/s^3); set-points streamed at 100 Hz through a \
                        position interface (the lab's ROS set-up, not the 1 kHz FCI loop); 10 ms \
                        transport, 30 ms tracking constant of a stiff joint impedance. Box: the \
                        front of its 855 mm reach at table height. Franka Hand, 20 N grip (of 70 N). Its gels are 10 % softer \
                        than the demonstration robot's and lit brighter.",
            },
            "gantry3d" => Profile {
                robot: RobotDescription {
                    name: "gantry3d".into(),
                    kind: CommandKind::DeltaPose,
                    rate_hz: 20.0,
                    limits: Limits {
                        max_speed: 0.20,
                        max_accel: 1.5,
                        max_jerk: 300.0,
                    },
                    workspace: WorkspaceBox::centred([0.11, 0.11, 0.10], [0.20, 0.20, 0.15]),
                    tool_to_base: tool_down(FRAC_PI_2),
                },
                latency_s: 0.050,
                lag_tau_s: 0.060,
                sensor_turn_rad: [0.0, 0.0],
                sensor_gain: 0.85,
                mounting: [SensorMounting::REFERENCE; 2],
                lighting: Lighting {
                    brightness: 0.85,
                    tint: [0.95, 0.95, 1.0],
                    gradient: [0.15, 0.0],
                },
                grasp: Grasp {
                    grip_force_n: 12.0,
                    finger_separation_m: 0.04,
                },
                viscous: None,
                notes: "3D printer frame (220 mm bed class) driven by G-code: short G1 moves at \
                        20 Hz; 50 ms of planner buffer; stepper travel 200 mm/s and 1.5 m/s^2 \
                        (common firmware travel settings); the gripper is mounted turned 90 deg \
                        about z, so tool x is base y. Hobby servo gripper, 12 N. Stiffer gels (0.85) \
                        and dimmer, bluer lighting.",
            },
            "lbr_med" => Profile {
                robot: RobotDescription {
                    name: "lbr_med".into(),
                    kind: CommandKind::DeltaPose,
                    rate_hz: 100.0,
                    limits: Limits {
                        max_speed: 0.5,
                        max_accel: 5.0,
                        max_jerk: 500.0,
                    },
                    workspace: WorkspaceBox::centred([0.55, 0.0, 0.40], [0.50, 0.50, 0.40]),
                    tool_to_base: tool_down(PI),
                },
                latency_s: 0.005,
                lag_tau_s: 0.020,
                sensor_turn_rad: [0.0, 0.0],
                sensor_gain: 0.95,
                mounting: [SensorMounting::REFERENCE; 2],
                lighting: Lighting {
                    brightness: 0.95,
                    tint: [1.0, 0.95, 0.9],
                    gradient: [0.08, -0.08],
                },
                grasp: Grasp {
                    grip_force_n: 20.0,
                    finger_separation_m: 0.04,
                },
                viscous: None,
                notes: "KUKA LBR Med 7 R800 in position mode over FRI at 100 Hz (FRI allows 1-5 ms; \
                        100 Hz matches the policy's rate); 5 ms transport, 20 ms tracking; TCP \
                        limits set conservatively for a medical arm near people (0.5 m/s, 5 m/s^2). \
                        Tool turned 180 deg about z, so tool x is base -x. The same arm as the \
                        demonstration robot but other fingers: gels 0.95, lighting 0.95.",
            },
            "duaro1" => Profile {
                robot: RobotDescription {
                    name: "duaro1".into(),
                    kind: CommandKind::DeltaPose,
                    rate_hz: 50.0,
                    limits: Limits {
                        max_speed: 0.25,
                        max_accel: 2.0,
                        max_jerk: 200.0,
                    },
                    workspace: WorkspaceBox::centred([0.40, 0.0, 0.20], [0.40, 0.50, 0.15]),
                    tool_to_base: tool_down(-FRAC_PI_2),
                },
                latency_s: 0.030,
                lag_tau_s: 0.050,
                sensor_turn_rad: [0.1, -0.1],
                sensor_gain: 0.90,
                mounting: [SensorMounting::REFERENCE; 2],
                lighting: Lighting {
                    brightness: 1.05,
                    tint: [0.98, 1.0, 0.95],
                    gradient: [-0.1, 0.1],
                },
                grasp: Grasp {
                    grip_force_n: 15.0,
                    finger_separation_m: 0.04,
                },
                viscous: None,
                notes: "Kawasaki duAro1 (dual-arm SCARA) through its controller's socket interface \
                        at 50 Hz with 30 ms latency; 250 mm/s is the collaborative speed of \
                        ISO/TS 15066 practice; the SCARA's 150 mm z stroke bounds the box. Sensors \
                        fitted 0.1 rad off the reference mounting, tool x is base -y; gels 0.9, \
                        lighting with the gradient reversed.",
            },
            "lbr_med_viscous" => Profile {
                robot: RobotDescription {
                    name: "lbr_med_viscous".into(),
                    kind: CommandKind::Velocity,
                    rate_hz: 1000.0,
                    limits: Limits {
                        max_speed: 0.5,
                        max_accel: 5.0,
                        max_jerk: 500.0,
                    },
                    workspace: WorkspaceBox::centred([0.55, 0.0, 0.40], [0.60, 0.60, 0.50]),
                    tool_to_base: tool_down(PI),
                },
                latency_s: 0.0,
                lag_tau_s: 0.0,
                sensor_turn_rad: [0.0, 0.0],
                sensor_gain: 1.0,
                mounting: [SensorMounting::REFERENCE; 2],
                lighting: Lighting::default(),
                grasp: Grasp {
                    grip_force_n: 20.0,
                    finger_separation_m: 0.04,
                },
                viscous: Some(Viscous {
                    damping: [DEMONSTRATION_DAMPING; 3],
                    mass_kg: 3.0,
                }),
                notes: "The demonstration robot: LBR Med in Cartesian impedance at 1 kHz (FRI) with \
                        zero stiffness, so the law is f = -B v. B = 30 N s/m makes a 5 N push a \
                        0.17 m/s motion, the range of the paper's demonstrations; 3 kg apparent \
                        mass. Its box contains every student's (the paper's workspace assumption).",
            },
            other => {
                return Err(Error::invalid(
                    "embodiment profile",
                    format!("{other:?} (known: {})", Profile::NAMES.join(", ")),
                ));
            }
        };
        Ok(p)
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<()> {
        self.robot.validate()?;
        let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !(finite_nonneg(self.latency_s) && finite_nonneg(self.lag_tau_s)) {
            return Err(Error::invalid(
                "profile timing",
                format!("latency {} s, lag {} s", self.latency_s, self.lag_tau_s),
            ));
        }
        for m in &self.mounting {
            m.validate()?;
        }
        if let Some(v) = &self.viscous {
            if !(v.mass_kg > 0.0 && v.damping.iter().all(|b| b.is_finite() && *b > 0.0)) {
                return Err(Error::invalid(
                    "viscous law",
                    format!("{v:?}: B > 0 and m > 0"),
                ));
            }
        }
        Ok(())
    }
}
