//! Test-only entry points, compiled in with the `fault-injection` feature
//! and never part of the header: tests/c/test_panics.c declares them.

use crate::status::{Failure, guard, tactile_status};

/// Makes every later call into `stage` (1 sensor, 2 perception, 3 policy,
/// 4 shaping, 5 embodiment; 0: none) panic, process-wide (6: the real-time
/// loop's perception thread fails to start).
#[unsafe(no_mangle)]
pub extern "C" fn tactile_testing_inject_panic(stage: u32) -> tactile_status {
    guard("tactile_testing_inject_panic", || {
        let stage = match stage {
            0 => None,
            n => Some(sdk::fault_injection::Stage::from_u32(n).ok_or_else(|| {
                Failure::new(
                    crate::status::TACTILE_ERR_INVALID_ARGUMENT,
                    format!("stage {n} is not 0-6"),
                )
            })?),
        };
        sdk::fault_injection::arm(stage);
        Ok(())
    })
}
