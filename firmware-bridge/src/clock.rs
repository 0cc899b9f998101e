//! The monotonic clock every timestamp here is on (`CLOCK_MONOTONIC`, ns:
//! comparable across processes on one host, which the tests use to check
//! true ages).

/// Nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64).saturating_mul(1_000_000_000) + t.tv_nsec as u64
}

/// How late this host wakes a sleeping thread right now: the largest
/// overshoot of `samples` sleeps of `sleep` each (the call takes about
/// `samples × sleep`). Timing tests set their upper bounds from it, so a
/// busy machine widens them instead of failing them, while "never early"
/// stays strict.
pub fn wake_latency(samples: u32, sleep: std::time::Duration) -> std::time::Duration {
    let mut worst = 0u64;
    for _ in 0..samples {
        let t = monotonic_ns();
        std::thread::sleep(sleep);
        let overshoot = (monotonic_ns() - t).saturating_sub(sleep.as_nanos() as u64);
        worst = worst.max(overshoot);
    }
    std::time::Duration::from_nanos(worst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wake_latency_measures_the_overshoot_not_the_sleep() {
        let t = monotonic_ns();
        let late = wake_latency(20, std::time::Duration::from_millis(1));
        let took = monotonic_ns() - t;
        // The 20 ms of sleeping are not counted; what is counted happened.
        assert!(took >= 20_000_000);
        assert!(
            late.as_nanos() as u64 <= took - 20_000_000,
            "{late:?} of {took} ns"
        );
    }
}
