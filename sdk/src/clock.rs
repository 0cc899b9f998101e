//! The host's monotonic clock in nanoseconds, the time base of every frame
//! timestamp (`CLOCK_MONOTONIC`, comparable across processes on one host).

/// Nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64).saturating_mul(1_000_000_000) + t.tv_nsec as u64
}

/// What a fixed-rate loop reads and sleeps on: [`Monotonic`] in every real
/// loop; tests put in a clock they move by hand, so that the loop's logic
/// (deadlines, overruns, lateness) is checked to the nanosecond without a
/// scheduler.
pub trait Clock {
    /// Now, ns.
    fn now_ns(&self) -> u64;
    /// Sleeps until the clock reads `deadline_ns` or later (it may wake
    /// early; callers that must not be early check [`Clock::now_ns`]).
    fn sleep_until(&self, deadline_ns: u64);
}

/// The host's `CLOCK_MONOTONIC` ([`monotonic_ns`]), slept on with absolute
/// deadlines (a late wake-up does not push later ones back).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Monotonic;

impl Clock for Monotonic {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        let ts = rustix::time::Timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as _,
            tv_nsec: (deadline_ns % 1_000_000_000) as _,
        };
        while let Err(rustix::io::Errno::INTR) =
            rustix::thread::clock_nanosleep_absolute(rustix::thread::ClockId::Monotonic, &ts)
        {
        }
    }
}
