//! Panics on demand, so that tests can show a panic in any stage of the
//! control path still stops the robot and is returned as an error, in Rust
//! and through the C ABI. Only a build with the `fault-injection` feature
//! can be armed; in every other build [`check`] compiles to nothing and
//! [`arm`] refuses.

/// A stage of the control path, where [`check`] is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Stage {
    /// A sensor delivering a frame (`TactileSensor::read_into`).
    Sensor = 1,
    /// The perception pipeline (`Pipeline::process`).
    Perception = 2,
    /// The policy's inference (`OnnxPolicy::infer`).
    Policy = 3,
    /// The command tick: watchdog, frame mapping, shaping (`CommandStage::step`).
    Shaping = 4,
    /// The robot taking a command (`Embodiment::command`).
    Embodiment = 5,
    /// Not a panic: the real-time loop's perception thread fails to start
    /// ([`fails_to_start`]).
    ThreadStart = 6,
}

impl Stage {
    /// Every stage that [`check`] makes panic, in the order of the control
    /// path.
    pub const ALL: [Stage; 5] = [
        Stage::Sensor,
        Stage::Perception,
        Stage::Policy,
        Stage::Shaping,
        Stage::Embodiment,
    ];

    /// The stage of a number (its `repr`), if any.
    pub fn from_u32(n: u32) -> Option<Stage> {
        Stage::ALL
            .into_iter()
            .chain([Stage::ThreadStart])
            .find(|s| *s as u32 == n)
    }
}

#[cfg(feature = "fault-injection")]
static ARMED: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// Makes every later [`check`] of `stage` panic (process-wide), or none
/// (`None`). Returns false, and does nothing, in a build without the
/// `fault-injection` feature.
pub fn arm(stage: Option<Stage>) -> bool {
    #[cfg(feature = "fault-injection")]
    {
        ARMED.store(
            stage.map_or(0, |s| s as u32),
            std::sync::atomic::Ordering::SeqCst,
        );
        true
    }
    #[cfg(not(feature = "fault-injection"))]
    {
        let _ = stage;
        false
    }
}

/// Whether a thread about to be started should fail to start instead
/// ([`Stage::ThreadStart`] armed). Always false without the feature.
#[inline(always)]
pub fn fails_to_start() -> bool {
    #[cfg(feature = "fault-injection")]
    return ARMED.load(std::sync::atomic::Ordering::Relaxed) == Stage::ThreadStart as u32;
    #[cfg(not(feature = "fault-injection"))]
    false
}

/// Panics if `stage` is armed. Empty without the `fault-injection` feature.
#[inline(always)]
pub fn check(stage: Stage) {
    #[cfg(feature = "fault-injection")]
    if ARMED.load(std::sync::atomic::Ordering::Relaxed) == stage as u32 {
        panic!("injected panic in the {stage:?} stage");
    }
    #[cfg(not(feature = "fault-injection"))]
    let _ = stage;
}
