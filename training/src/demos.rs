//! Demonstrations: the paper's data collection (§4.A) on the simulated
//! demonstration robot. A human guides a grasped object across the
//! workspace of `lbr_med_viscous` (f = −B v), a different object in each
//! episode, at changing effort so velocities span a wide range of
//! magnitudes and directions. Each episode is written as an MCAP recording
//! in the recording contract, so a lab's real recordings take exactly the
//! same path into the dataset.

use std::path::{Path, PathBuf};

use serde::Serialize;
use tactile::embodiment::WorkspaceBox;
use tactile::perception::PipelineConfig;
use tactile::record::{Recorder, RecorderOptions};
use tactile_sim::profile::Profile;
use tactile_sim::{GraspedObject, Operator, Tour, WorldConfig, record_demonstration};

use crate::error::Result;

/// How many episodes, how long, how fast.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DemoConfig {
    /// Episodes, one object each (the paper: 62).
    pub episodes: usize,
    /// Seconds per episode (62 × 14.5 s at 30 Hz ≈ 27,000 pairs, the
    /// paper's count).
    pub seconds: f64,
    /// Camera rate, Hz.
    pub camera_hz: f64,
    /// Robot-state rate (twist, pose, wrench), Hz.
    pub state_hz: f64,
    /// Seed of objects, tours and sensors.
    pub seed: u64,
    /// Range of the demonstrator's per-leg force limit, N (`None`: that of
    /// [`Tour::across`]).
    pub effort_n: Option<[f64; 2]>,
    /// The demonstrator's pauses with the hand off the object: the chance
    /// of one after each leg and its length, s (`None`: those of
    /// [`Tour::across`]). The gel's shear takes seconds to creep back after
    /// a release; a pause longer than that shows the policy what a released
    /// object looks like.
    pub pauses: Option<(f64, f64)>,
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            episodes: 62,
            seconds: 14.5,
            camera_hz: 30.0,
            state_hz: 100.0,
            seed: 1,
            effort_n: None,
            pauses: None,
        }
    }
}

/// One recorded episode.
#[derive(Debug, Clone, Serialize)]
pub struct Episode {
    /// Its number.
    pub index: usize,
    /// Its seed (sensors, operator, object).
    pub seed: u64,
    /// The object grasped.
    pub object: GraspedObject,
    /// The recording.
    pub path: PathBuf,
    /// Frame pairs recorded.
    pub frames: u64,
}

/// The seed of episode `index`.
pub fn episode_seed(config: &DemoConfig, index: usize) -> u64 {
    config
        .seed
        .wrapping_mul(1_000_003)
        .wrapping_add(index as u64)
}

/// The world of episode `index`: the demonstration robot, a random object,
/// a tour across the workspace less a 5 cm margin.
pub fn episode_world(config: &DemoConfig, index: usize) -> Result<WorldConfig> {
    let profile = Profile::by_name("lbr_med_viscous")?;
    let seed = episode_seed(config, index);
    let ws = profile.robot.workspace;
    let margin = 0.05;
    let region = WorkspaceBox {
        min: ws.min.map(|v| v + margin),
        max: ws.max.map(|v| v - margin),
    };
    let mut tour = Tour::across(region, seed);
    if let Some([lo, hi]) = config.effort_n {
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
            return Err(crate::Error::invalid(
                "demonstration effort",
                format!("{lo}..{hi} N: want 0 < low <= high, finite"),
            ));
        }
        tour.force_range_n = [lo, hi];
    }
    if let Some((chance, seconds)) = config.pauses {
        if !((0.0..=1.0).contains(&chance) && seconds.is_finite() && seconds > 0.0) {
            return Err(crate::Error::invalid(
                "demonstration pauses",
                format!("chance {chance}, {seconds} s: want a chance in 0..=1 and seconds > 0"),
            ));
        }
        tour.pause_probability = chance;
        tour.pause_s = seconds;
    }
    let mut world = WorldConfig::new(profile, Operator::Tour(tour), PipelineConfig::default());
    world.seed = seed;
    world.camera_hz = config.camera_hz;
    world.object = GraspedObject::random(seed);
    Ok(world)
}

/// Records episode `index` to `dir/episode_NNN.mcap`.
pub fn record_episode(config: &DemoConfig, index: usize, dir: &Path) -> Result<Episode> {
    let world = episode_world(config, index)?;
    let object = world.object;
    let path = dir.join(format!("episode_{index:03}.mcap"));
    let mut recorder = Recorder::create(&path, RecorderOptions::default())?;
    let report = record_demonstration(world, config.seconds, config.state_hz, &mut recorder)?;
    recorder.finish()?;
    Ok(Episode {
        index,
        seed: episode_seed(config, index),
        object,
        path,
        frames: report.frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demonstrators_effort_reaches_their_tour_and_is_checked() {
        let config = DemoConfig {
            effort_n: Some([2.0, 20.0]),
            ..DemoConfig::default()
        };
        let world = episode_world(&config, 3).unwrap();
        match world.operator {
            Operator::Tour(t) => assert_eq!(t.force_range_n, [2.0, 20.0]),
            other => panic!("a tour, not {other:?}"),
        }
        let default = episode_world(&DemoConfig::default(), 3).unwrap();
        match default.operator {
            Operator::Tour(t) => assert_eq!(t.force_range_n, [2.0, 12.0]),
            other => panic!("a tour, not {other:?}"),
        }
        for bad in [[0.0, 5.0], [8.0, 4.0], [2.0, f64::NAN]] {
            let config = DemoConfig {
                effort_n: Some(bad),
                ..DemoConfig::default()
            };
            let err = episode_world(&config, 3).unwrap_err().to_string();
            assert!(err.contains("demonstration effort"), "{bad:?}: {err}");
        }
    }

    #[test]
    fn the_demonstrators_pauses_reach_their_tour_and_are_checked() {
        let config = DemoConfig {
            pauses: Some((0.5, 2.5)),
            ..DemoConfig::default()
        };
        match episode_world(&config, 3).unwrap().operator {
            Operator::Tour(t) => assert_eq!((t.pause_probability, t.pause_s), (0.5, 2.5)),
            other => panic!("a tour, not {other:?}"),
        }
        match episode_world(&DemoConfig::default(), 3).unwrap().operator {
            Operator::Tour(t) => assert_eq!((t.pause_probability, t.pause_s), (0.25, 0.6)),
            other => panic!("a tour, not {other:?}"),
        }
        for bad in [(1.5, 2.0), (-0.1, 2.0), (0.5, 0.0), (0.5, f64::INFINITY)] {
            let config = DemoConfig {
                pauses: Some(bad),
                ..DemoConfig::default()
            };
            let err = episode_world(&config, 3).unwrap_err().to_string();
            assert!(err.contains("demonstration pauses"), "{bad:?}: {err}");
        }
    }
}
