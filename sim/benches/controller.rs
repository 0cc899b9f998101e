//! The command path: shaping + frame mapping + command to a simulated robot.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use tactile::controller::{
    CommandStage, Published, ShapingConfig, TactileVelocity, VelocityShaper,
};
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;

fn command_path(c: &mut Criterion) {
    let profile = Profile::by_name("panda").unwrap();
    let workspace = profile.robot.workspace;
    let mut shaper = VelocityShaper::new(ShapingConfig::default(), &profile.robot.limits).unwrap();
    let position = workspace.centre();
    let mut k = 0u64;
    c.bench_function("shaping step", |b| {
        b.iter(|| {
            k += 1;
            // Alternate targets so the tracker never settles.
            let target = if k % 50 < 25 {
                Vector3::new(0.1, 0.02, -0.03)
            } else {
                Vector3::new(-0.05, 0.0, 0.04)
            };
            black_box(shaper.step(Some(black_box(target)), 0.01, &position, &workspace))
        })
    });

    let mut robot = SimEmbodiment::new(profile, None).unwrap();
    let mut stage = CommandStage::new(ShapingConfig::default(), &mut robot).unwrap();
    let mut now = 0u64;
    let mut seq = 0u64;
    c.bench_function("command step + sim robot step", |b| {
        b.iter(|| {
            now += 10_000_000;
            seq += 1;
            let tool = if seq % 50 < 25 {
                Vector3::new(0.1, 0.0, 0.02)
            } else {
                Vector3::new(-0.1, 0.03, 0.0)
            };
            let latest = Published {
                value: TactileVelocity {
                    tool: Some(tool),
                    capture_ns: now - 5_000_000,
                    error: None,
                },
                seq,
            };
            let report = stage.step(Some(latest), now, &mut robot).unwrap();
            // The simulated robot's own step is inside the timing too (an
            // upper bound on the command path).
            robot.step(0.01, &Vector3::zeros());
            black_box(report)
        })
    });
}

criterion_group!(benches, command_path);
criterion_main!(benches);
