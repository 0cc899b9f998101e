//! A warm perception tick allocates nothing: a counting global allocator
//! watches every thread (the worker included) while the pipeline runs.
//!
//! Its own test binary without the libtest harness, so no other test or
//! harness thread allocates while it counts.

use tactile::frame::SensorId;
use tactile::perception::{Mode, Pipeline, PipelineConfig, Representation};
use tactile::sensor::TactileSensor;
use tactile_sim::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};

#[path = "../../sdk/tests/common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations;

fn check(mode: Mode, representation: Representation, parallel: bool) {
    let config = PipelineConfig {
        mode,
        representation,
        parallel,
        ..PipelineConfig::default()
    };
    let before = allocations();
    let mut pipeline = Pipeline::new(config).unwrap();
    // The counter works: building the pipeline allocates its buffers.
    assert!(allocations() - before > 10, "the allocator is not counting");
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 1)).unwrap();
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 2)).unwrap();
    let (mut l, mut r) = (left.read().unwrap(), right.read().unwrap());
    pipeline.set_base(SensorId::Left, &l.image).unwrap();
    pipeline.set_base(SensorId::Right, &r.image).unwrap();
    let load = ContactLoad {
        shear: [3.0, -2.0],
        normal: 8.0,
        torsion: 0.01,
    };
    left.set_load(load);
    right.set_load(load);
    // Rendering a frame allocates nothing either (it writes into the frame).
    let before = allocations();
    left.read_into(&mut l).unwrap();
    right.read_into(&mut r).unwrap();
    let render = allocations() - before;
    // Warm up: the first ticks may touch lazily initialised state.
    for _ in 0..3 {
        pipeline.process(&l.image, &r.image).unwrap();
    }
    let before = allocations();
    let ticks = 40;
    for k in 0..ticks {
        // Some ticks with the caller late, so both sides of the hand-over
        // take their blocking paths (std's channels allocated there once).
        if k % 4 == 0 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        pipeline.process(&l.image, &r.image).unwrap();
    }
    let during = allocations() - before;
    let name = format!(
        "{}/{}/{}",
        mode,
        representation.name(),
        if parallel { "parallel" } else { "serial" }
    );
    println!("{name}: {during} allocations in {ticks} warm ticks, {render} rendering two frames");
    assert_eq!(during, 0, "{name}: a warm tick allocated");
    assert_eq!(render, 0, "{name}: rendering a synthetic frame allocated");
}

fn main() {
    for parallel in [true, false] {
        check(Mode::Compat, Representation::Hhd, parallel);
        check(Mode::Fast, Representation::Hhd, parallel);
        check(Mode::Compat, Representation::ShearField, parallel);
        check(
            Mode::Fast,
            Representation::Tactile {
                rows: 80,
                cols: 107,
            },
            parallel,
        );
    }
    println!("zero_alloc: ok");
}
