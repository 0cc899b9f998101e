//! The closed loop from Rust: the shipped policy drives a simulated Franka
//! Panda while a simulated person pushes the grasped object along the tool's
//! x axis with 3 N; the robot must yield along that axis.
//!
//! ```sh
//! cargo run -p tactile-examples --example closed_loop [MODEL.onnx]
//! ```
//!
//! The same three steps work with a real robot: load the model (its
//! pipeline comes with it), configure the robot, run the loop. Here the
//! robot, the person and the two GelSlims are `tactile_sim`'s.

use nalgebra::Vector3;
use tactile::policy::{DEFAULT_MODEL, LoadOptions, find_model, load};
use tactile_sim::{Nuisances, Operator, Profile, WorldConfig, run_closed_loop};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A model given on the command line, else the shipped one (found in
    // $TACTILE_MODELS_DIR, the install prefix, or this source tree).
    let model = match std::env::args_os().nth(1) {
        Some(path) => path.into(),
        None => find_model(DEFAULT_MODEL)?,
    };
    // The pipeline the model was trained on comes with it.
    let loaded = load(&model, &LoadOptions::default())?;
    println!(
        "{}: {} in {} mode",
        model.display(),
        loaded.pipeline.representation.name(),
        loaded.pipeline.mode
    );

    let profile = Profile::by_name("panda")?;
    let push = Operator::Push {
        force_tool: Vector3::new(3.0, 0.0, 0.0),
    };
    let mut config = WorldConfig::new(profile.clone(), push, loaded.pipeline);
    // The ideal sensor and grasp: this shows the three steps. The world
    // with creep, hysteresis, lever arms and camera noise (the default) is
    // where `tactile qualify` judges a policy against the viscous reference.
    config.nuisances = Nuisances::none();
    let report = run_closed_loop(config, loaded.policy, 2.0)?;

    let moved = Vector3::from(report.final_position) - Vector3::from(report.start_position);
    let along = profile.robot.tool_to_base * Vector3::x();
    let cos = moved.dot(&along) / moved.norm().max(f64::MIN_POSITIVE);
    println!(
        "{}: moved {:.1} mm in 2 s, {:.3} cosine to the push, peak {:.3} m/s, {} ticks, {} missed",
        profile.robot.name,
        moved.norm() * 1e3,
        cos,
        report.max_speed,
        report.ticks,
        report.missed_deadlines
    );
    // A compliant robot yields along the push: at least 2 cm and within
    // about 25 degrees of it (the shipped policy: about 22 cm, cosine 1.00).
    if moved.norm() < 0.02 || cos < 0.9 {
        return Err(format!("the robot did not yield to the push: {moved:?}").into());
    }
    Ok(())
}
