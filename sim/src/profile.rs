//! Profiles of the paper's robots for the simulated embodiment, and the
//! description files they are read from (docs/src/description-files.md).
//!
//! The four student robots are position-controlled: they take delta-pose
//! set-point corrections at their own rate, after a transport latency, and
//! track the set-point with a first-order lag within their limits. The
//! demonstration robot (`lbr_med_viscous`) runs the viscous law f = −B v as
//! a mass-damper and is moved by the human's force alone.
//!
//! Every built-in profile is a shipped file, `profiles/NAME.toml`, compiled
//! in (one source of truth) and installed beside the models; each number
//! there is written down with its source or reason. The core sections
//! (`[robot]`, `[[sensor]]`, `[shaping]`) are the SDK's
//! ([`tactile::description`]); `[simulation]` is read here.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::synthetic::{Grasp, Lighting};
use tactile::controller::ShapingConfig;
use tactile::description::units::{
    self, Angle, Damping, Duration, Force, Length, Mass, NonNegative, Number, Positive, Quantity,
};
use tactile::description::{Description, Interface, SensorInput, toml_string};
use tactile::embodiment::RobotDescription;
use tactile::error::{Error, Result};
use tactile::perception::{GAIN_RANGE, SensorMounting};

/// The demonstration robot's damping B, N·s/m (paper §4.A: the viscous law
/// f = −B v the policy learns to imitate). A 5 N push is then 0.17 m/s, the
/// range of the paper's demonstrations. `profiles/lbr_med_viscous.toml`
/// states the same number (a test holds them equal).
pub const DEMONSTRATION_DAMPING: f64 = 30.0;

/// The viscous law of the demonstration robot: `m a = f − B v`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Viscous {
    /// Diagonal damping B, N·s/m, base frame.
    pub damping: [f64; 3],
    /// Apparent Cartesian mass of the impedance controller, kg.
    pub mass_kg: f64,
}

/// The environment variable naming a folder of description files, looked
/// in first by [`find_profile`].
pub const PROFILES_DIR_ENV: &str = "TACTILE_PROFILES_DIR";

/// The shipped files' text, by name (compiled in: [`Profile::by_name`]
/// reads these, so the files are the one source of truth).
pub const BUILT_IN: [(&str, &str); 5] = [
    ("panda", include_str!("../../profiles/panda.toml")),
    ("gantry3d", include_str!("../../profiles/gantry3d.toml")),
    ("lbr_med", include_str!("../../profiles/lbr_med.toml")),
    ("duaro1", include_str!("../../profiles/duaro1.toml")),
    (
        "lbr_med_viscous",
        include_str!("../../profiles/lbr_med_viscous.toml"),
    ),
];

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
    pub notes: String,
    /// How the robot is reached (`[robot.interface]`).
    pub interface: Interface,
    /// Each sensor's image source and size (left, right).
    pub sensor_inputs: [SensorInput; 2],
    /// The controller's velocity shaping (`[shaping]`; the defaults for
    /// keys the file does not give). [`crate::WorldConfig::new`] takes it.
    pub shaping: ShapingConfig,
    /// Whether the file had a `[simulation]` section. Without one the
    /// simulation fields hold neutral values (no latency or lag, reference
    /// sensors, default lighting and grasp) and `sim:` runs refuse it.
    pub has_simulation: bool,
}

impl Profile {
    /// Every profile's name.
    pub const NAMES: [&'static str; 5] =
        ["panda", "gantry3d", "lbr_med", "duaro1", "lbr_med_viscous"];

    /// The four student robots.
    pub const STUDENTS: [&'static str; 4] = ["panda", "gantry3d", "lbr_med", "duaro1"];

    /// The built-in profile called `name` (its shipped file, compiled in).
    ///
    /// Errors: no such profile ([`tactile::ErrorKind::InvalidArgument`], listing them).
    pub fn by_name(name: &str) -> Result<Profile> {
        match BUILT_IN.iter().find(|(n, _)| *n == name) {
            Some((n, text)) => Profile::from_toml(text, &format!("profiles/{n}.toml")),
            None => Err(Error::invalid(
                "embodiment profile",
                format!("{name:?} (known: {})", Profile::NAMES.join(", ")),
            )),
        }
    }

    /// The shipped file of built-in profile `name`, as compiled in.
    pub fn built_in_text(name: &str) -> Option<&'static str> {
        BUILT_IN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
    }

    /// A description file's text; `origin` (its path) names it in errors.
    ///
    /// Errors: [`tactile::ErrorKind::InvalidArgument`], as
    /// `origin:line:col: key: what is wrong`.
    pub fn from_toml(text: &str, origin: &str) -> Result<Profile> {
        let d = Description::<SimulationSection>::from_toml(text, origin)?;
        let Description {
            robot,
            interface,
            sensor_inputs,
            mounting,
            shaping,
            simulation,
        } = d;
        let has_simulation = simulation.is_some();
        let mut profile = Profile {
            robot,
            // Neutral simulation values for a file without [simulation]
            // (has_simulation says so; sim: runs refuse it).
            latency_s: 0.0,
            lag_tau_s: 0.0,
            sensor_turn_rad: [0.0; 2],
            sensor_gain: 1.0,
            mounting,
            lighting: Lighting::default(),
            grasp: Grasp::default(),
            viscous: None,
            notes: String::new(),
            interface,
            sensor_inputs,
            shaping,
            has_simulation,
        };
        if let Some(sim) = simulation {
            profile.latency_s = sim.latency.si();
            profile.lag_tau_s = sim.lag_tau.si();
            profile.sensor_turn_rad = sim.sensor_turn.map(|q| q.si());
            profile.sensor_gain = sim.sensor_gain.0;
            if let Some(l) = sim.lighting {
                profile.lighting = Lighting {
                    brightness: l.brightness.0 as f32,
                    tint: l.tint.map(|n| n.0 as f32),
                    gradient: l.gradient.map(|n| n.0 as f32),
                };
            }
            if let Some(g) = sim.grasp {
                profile.grasp = Grasp {
                    grip_force_n: g.grip_force.si(),
                    finger_separation_m: g.finger_separation.si(),
                };
            }
            profile.viscous = sim.viscous.map(|v| Viscous {
                damping: v.damping.map(|q| q.si()),
                mass_kg: v.mass.si(),
            });
            profile.notes = sim.notes.unwrap_or_default();
        }
        profile
            .validate()
            .map_err(|e| Error::invalid("description file", format!("{origin}: {e}")))?;
        Ok(profile)
    }

    /// The description file at `path`. A relative `key_file` of a udp
    /// interface is taken relative to the file's folder.
    ///
    /// Errors: the file cannot be read ([`tactile::ErrorKind::Io`]); its
    /// contents as [`Profile::from_toml`].
    pub fn from_file(path: &Path) -> Result<Profile> {
        let text = std::fs::read_to_string(path).map_err(|error| Error::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let mut profile = Profile::from_toml(&text, &path.display().to_string())?;
        if let Interface::Udp(udp) = &mut profile.interface {
            if udp.key_file.is_relative() {
                let dir = path.parent().unwrap_or(Path::new(""));
                udp.key_file = dir.join(&udp.key_file);
            }
        }
        Ok(profile)
    }

    /// A built-in name, a path ending in `.toml`, or `NAME` of a
    /// `NAME.toml` in the profile folders ([`find_profile`]).
    pub fn load(spec: &str) -> Result<Profile> {
        if spec.ends_with(".toml") {
            return Profile::from_file(Path::new(spec));
        }
        if Profile::built_in_text(spec).is_some() {
            return Profile::by_name(spec);
        }
        match find_profile(spec) {
            Ok(path) => Profile::from_file(&path),
            Err(_) => Profile::by_name(spec),
        }
    }

    /// The description file of this profile: every key, SI units, values
    /// that read back to an equal profile ([`Profile::from_toml`]).
    pub fn to_toml(&self) -> String {
        use units::format as q;
        let d = Description::<()> {
            robot: self.robot.clone(),
            interface: self.interface.clone(),
            sensor_inputs: self.sensor_inputs.clone(),
            mounting: self.mounting,
            shaping: self.shaping,
            simulation: None,
        };
        let mut out = format!(
            "# {}: written by Profile::to_toml (SI units).\n\n",
            self.robot.name
        );
        out += &d.core_toml();
        if !self.has_simulation {
            return out;
        }
        let n = units::number;
        let f = |v: f32| n(f64::from(v));
        out += "\n[simulation]\n";
        out += &format!("latency = {}\n", q::<Duration>(self.latency_s));
        out += &format!("lag_tau = {}\n", q::<Duration>(self.lag_tau_s));
        out += &format!(
            "sensor_turn = [{}, {}]\n",
            q::<Angle>(self.sensor_turn_rad[0]),
            q::<Angle>(self.sensor_turn_rad[1])
        );
        out += &format!("sensor_gain = {}\n", n(self.sensor_gain));
        if !self.notes.is_empty() {
            out += &format!("notes = {}\n", toml_string(&self.notes));
        }
        let l = &self.lighting;
        out += "\n[simulation.lighting]\n";
        out += &format!("brightness = {}\n", f(l.brightness));
        out += &format!(
            "tint = [{}, {}, {}]\n",
            f(l.tint[0]),
            f(l.tint[1]),
            f(l.tint[2])
        );
        out += &format!("gradient = [{}, {}]\n", f(l.gradient[0]), f(l.gradient[1]));
        out += "\n[simulation.grasp]\n";
        out += &format!("grip_force = {}\n", q::<Force>(self.grasp.grip_force_n));
        out += &format!(
            "finger_separation = {}\n",
            q::<Length>(self.grasp.finger_separation_m)
        );
        if let Some(v) = &self.viscous {
            out += "\n[simulation.viscous]\n";
            out += &format!(
                "damping = [{}, {}, {}]\n",
                q::<Damping>(v.damping[0]),
                q::<Damping>(v.damping[1]),
                q::<Damping>(v.damping[2])
            );
            out += &format!("mass = {}\n", q::<Mass>(v.mass_kg));
        }
        out
    }

    /// The core of this profile: what a real driver needs.
    pub fn robot(&self) -> &RobotDescription {
        &self.robot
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
        self.shaping.validate()?;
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

/// `[simulation]`: what only the simulator uses.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSection {
    latency: NonNegative<Duration>,
    lag_tau: NonNegative<Duration>,
    sensor_turn: [Quantity<Angle>; 2],
    sensor_gain: SimGain,
    notes: Option<String>,
    lighting: Option<RawLighting>,
    grasp: Option<RawGrasp>,
    viscous: Option<RawViscous>,
}

/// The simulated gel's true gain, in [`GAIN_RANGE`].
struct SimGain(f64);

impl<'de> Deserialize<'de> for SimGain {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        use serde::de::Error as _;
        let v = Number::deserialize(d)?.0;
        let (lo, hi) = GAIN_RANGE;
        if (lo..=hi).contains(&v) {
            Ok(SimGain(v))
        } else {
            Err(D::Error::custom(format!("gain {v} is outside {lo}..={hi}")))
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLighting {
    brightness: Number,
    tint: [Number; 3],
    gradient: [Number; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGrasp {
    grip_force: Positive<Force>,
    finger_separation: Positive<Length>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawViscous {
    damping: [Positive<Damping>; 3],
    mass: Positive<Mass>,
}

/// The folders description files are looked for in, in order:
/// `$TACTILE_PROFILES_DIR`, `<exe dir>/../share/tactile/profiles` (`make
/// install`), and the source tree's `profiles/` above the executable, as
/// the models are (`tactile::policy::find_model`).
pub fn profile_dirs() -> Vec<(&'static str, PathBuf)> {
    let mut dirs = Vec::new();
    if let Some(env) = std::env::var_os(PROFILES_DIR_ENV).filter(|v| !v.is_empty()) {
        dirs.push((PROFILES_DIR_ENV, PathBuf::from(env)));
    }
    let exe = std::env::current_exe().ok();
    let exe_dir = exe.as_deref().and_then(Path::parent);
    if let Some(prefix) = exe_dir.and_then(Path::parent) {
        dirs.push(("install prefix", prefix.join("share/tactile/profiles")));
    }
    if let Some(tree) = exe_dir.and_then(|dir| {
        dir.ancestors().find_map(|d| {
            let manifest = std::fs::read_to_string(d.join("Cargo.toml")).ok()?;
            let is_workspace = manifest.lines().any(|l| l.trim() == "[workspace]");
            let profiles = d.join("profiles");
            (is_workspace && profiles.is_dir()).then_some(profiles)
        })
    }) {
        dirs.push(("source tree", tree));
    }
    dirs
}

/// `NAME.toml` in the first of [`profile_dirs`] that has it.
///
/// Errors: `name` is a path ([`tactile::ErrorKind::InvalidArgument`]); no
/// folder has it ([`tactile::ErrorKind::Io`], listing every place looked).
pub fn find_profile(name: &str) -> Result<PathBuf> {
    let stem = name.strip_suffix(".toml").unwrap_or(name);
    if stem.is_empty() || name.contains(['/', '\\', '\0']) || stem.starts_with('.') {
        return Err(Error::invalid(
            "profile name",
            format!("{name:?}: a name like \"panda\", not a path"),
        ));
    }
    let dirs = profile_dirs();
    for (_, dir) in &dirs {
        let candidate = dir.join(format!("{stem}.toml"));
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    let looked: Vec<String> = dirs
        .iter()
        .map(|(what, d)| format!("{what} {}", d.display()))
        .collect();
    Err(Error::Io {
        path: PathBuf::from(format!("{stem}.toml")),
        error: std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("no such profile; looked in {}", looked.join("; ")),
        ),
    })
}
