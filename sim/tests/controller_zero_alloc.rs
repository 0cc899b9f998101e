//! A warm controller tick allocates nothing: perception, the ONNX policy,
//! shaping, the frame mapping and the command to a simulated robot, under a
//! counting global allocator that sees every thread.
//!
//! Its own test binary without the libtest harness, so nothing else
//! allocates while it counts.

use nalgebra::Vector3;
use tactile::controller::{ShapingConfig, TactileCompliance};
use tactile::embodiment::Embodiment;
use tactile::frame::{Frame, SensorId};
use tactile::perception::PipelineConfig;
use tactile::policy::{OnnxOptions, OnnxPolicy};
use tactile::sensor::{FramePair, TactileSensor};
use tactile_sim::DEMONSTRATION_DAMPING;
use tactile_sim::embodiment::SimEmbodiment;
use tactile_sim::profile::Profile;
use tactile_sim::reference_policy_model;
use tactile_sim::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};

#[path = "../../sdk/tests/common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::count;

fn main() {
    let profile = Profile::by_name("panda").unwrap();
    let pipeline = PipelineConfig::default();
    let model = reference_policy_model(&pipeline, &profile.grasp, DEMONSTRATION_DAMPING).unwrap();
    let policy =
        OnnxPolicy::from_bytes("reference", &model, &pipeline, &OnnxOptions::default()).unwrap();
    let mut robot = SimEmbodiment::new(profile, None).unwrap();
    let mut controller =
        TactileCompliance::new(pipeline, policy, ShapingConfig::default(), &mut robot).unwrap();
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 1)).unwrap();
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 2)).unwrap();
    let mut pair = FramePair {
        left: Frame::blank(SensorId::Left, 320, 427),
        right: Frame::blank(SensorId::Right, 320, 427),
    };
    left.read_into(&mut pair.left).unwrap();
    right.read_into(&mut pair.right).unwrap();
    controller.tare(&pair).unwrap();
    let load = ContactLoad {
        shear: [2.0, 0.0],
        normal: 15.0,
        torsion: 0.0,
    };
    left.set_load(load);
    right.set_load(ContactLoad {
        shear: [-2.0, 0.0],
        ..load
    });

    let mut now_ns = 0u64;
    let mut tick = |controller: &mut TactileCompliance<OnnxPolicy>,
                    robot: &mut SimEmbodiment,
                    pair: &mut FramePair| {
        left.read_into(&mut pair.left).unwrap();
        right.read_into(&mut pair.right).unwrap();
        now_ns = pair.left.capture_ns + 5_000_000;
        let answer = controller.perceive(pair);
        assert!(answer.tool.is_some(), "{answer:?}");
        for _ in 0..3 {
            controller.command_step(now_ns, robot).unwrap();
            robot.step(0.01, &Vector3::zeros());
            now_ns += 10_000_000;
        }
    };
    for _ in 0..5 {
        tick(&mut controller, &mut robot, &mut pair);
    }
    let ((), allocations) = count(|| {
        for _ in 0..20 {
            tick(&mut controller, &mut robot, &mut pair);
        }
    });
    println!(
        "controller tick (frames, perception, policy, 3 command steps): {allocations} allocations in 20 warm ticks"
    );
    assert_eq!(allocations, 0, "a warm controller tick allocated");
    let moving = robot.state().unwrap().velocity.norm();
    assert!(moving > 0.01, "the loop really ran: robot speed {moving}");

    // The command step alone, at the robot's rate, with a stale answer too.
    let ((), allocations) = count(|| {
        for _ in 0..1000 {
            controller.command_step(now_ns, &mut robot).unwrap();
            robot.step(0.01, &Vector3::zeros());
            now_ns += 10_000_000;
        }
    });
    println!("command step: {allocations} allocations in 1000 steps (stale, ramping to a stop)");
    assert_eq!(allocations, 0, "a command step allocated");
    println!("controller_zero_alloc: ok");
}
