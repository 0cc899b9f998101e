//! Step-form overhead: one controller command step through the C ABI
//! (`tactile_controller_step`: handle check, panic guard, locks, struct
//! conversion) against the same step on the Rust API, side by side.

#![allow(unsafe_code)] // it calls the C ABI, as a C host would

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use sdk::controller::{CommandStage, Published, ShapingConfig, TactileVelocity};
use sdk::embodiment::{Capabilities, Command, Embodiment, EmbodimentState, WorkspaceBox};
use sdk::frame::SensorId;
use sdk::perception::PipelineConfig;
use sdk::sensor::TactileSensor;
use tactile::controller::*;
use tactile::policy::*;
use tactile_sim::DEMONSTRATION_DAMPING;
use tactile_sim::profile::Profile;
use tactile_sim::synthetic::{SyntheticConfig, SyntheticGelSlim};

/// A host robot on the Rust side: records what it is told (as the C
/// API's adapter does).
struct Host {
    profile: Profile,
    last: Option<Command>,
}

impl Embodiment for Host {
    fn name(&self) -> &str {
        "host"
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
    fn state(&mut self) -> sdk::Result<EmbodimentState> {
        Ok(EmbodimentState {
            position: self.profile.robot.workspace.centre(),
            velocity: Vector3::zeros(),
            tool_to_base: self.profile.robot.tool_to_base,
            time_ns: 0,
        })
    }
    fn command(&mut self, command: &Command) -> sdk::Result<()> {
        self.last = Some(*command);
        Ok(())
    }
    fn stop(&mut self) -> sdk::Result<()> {
        Ok(())
    }
}

fn step_overhead(c: &mut Criterion) {
    let profile = Profile::by_name("panda").unwrap();
    let now = 10_000_000_000u64;
    let tool = Vector3::new(0.08, 0.02, -0.03);

    // Rust: the command stage with a fresh answer.
    let mut host = Host {
        profile: profile.clone(),
        last: None,
    };
    let mut stage = CommandStage::new(ShapingConfig::default(), &mut host).unwrap();
    let latest = Published {
        value: TactileVelocity {
            tool: Some(tool),
            capture_ns: now - 1_000_000,
            error: None,
        },
        seq: 1,
    };

    // C ABI: a controller fed one pair so its answer is fresh.
    let pipeline = PipelineConfig::default();
    let model =
        tactile_sim::reference_policy_model(&pipeline, &profile.grasp, DEMONSTRATION_DAMPING)
            .unwrap();
    let path = std::env::temp_dir().join(format!("tactile-step-bench-{}.onnx", std::process::id()));
    std::fs::write(&path, model).unwrap();
    let cpath = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    let mut policy: *mut tactile_policy = std::ptr::null_mut();
    // SAFETY: valid C string and out pointer; NULL options mean defaults.
    assert_eq!(
        unsafe {
            tactile_policy_load(
                cpath.as_ptr(),
                std::ptr::null(),
                std::ptr::null(),
                &mut policy,
            )
        },
        tactile::status::TACTILE_OK
    );
    let mut options = std::mem::MaybeUninit::uninit();
    // SAFETY: writable options struct.
    unsafe { tactile_controller_options_default(options.as_mut_ptr()) };
    // SAFETY: initialised just above.
    let options = unsafe { options.assume_init() };
    let mut controller: *mut tactile_controller = std::ptr::null_mut();
    // SAFETY: valid options, a live policy (moved in), an out pointer.
    assert_eq!(
        unsafe { tactile_controller_new(&options, policy, &mut controller) },
        tactile::status::TACTILE_OK
    );
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 1)).unwrap();
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 2)).unwrap();
    let (l, r) = (left.read().unwrap().image, right.read().unwrap().image);
    let n = l.as_bytes().len();
    // SAFETY: live handle and buffers of `n` bytes.
    unsafe {
        tactile_controller_tare(controller, l.as_bytes().as_ptr(), r.as_bytes().as_ptr(), n);
        tactile_controller_feed(
            controller,
            l.as_bytes().as_ptr(),
            r.as_bytes().as_ptr(),
            n,
            now - 1_000_000,
            std::ptr::null_mut(),
        );
    }
    let centre = profile.robot.workspace.centre();
    let state = tactile_robot_state {
        position: centre.into(),
        velocity: [0.0; 3],
        time_ns: now,
    };
    let mut command = tactile_command {
        kind: 0,
        value: [0.0; 3],
        velocity: [0.0; 3],
        position: [0.0; 3],
        hold: 0,
    };

    let mut group = c.benchmark_group("controller step");
    group.bench_function("rust CommandStage::step", |b| {
        b.iter(|| {
            let report = stage
                .step(Some(black_box(latest)), black_box(now), &mut host)
                .unwrap();
            // Stay near the centre so the wall brake never engages.
            stage.sync_position(centre);
            black_box(report)
        })
    });
    group.bench_function("C ABI tactile_controller_step", |b| {
        b.iter(|| {
            // SAFETY: live handle, valid state and command structs.
            let s = unsafe {
                tactile_controller_step(controller, black_box(&state), black_box(now), &mut command)
            };
            black_box((s, command.kind))
        })
    });
    group.finish();
    tactile_controller_free(controller);
    let _ = std::fs::remove_file(path);
}

criterion_group!(benches, step_overhead);
criterion_main!(benches);
