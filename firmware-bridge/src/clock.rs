//! The monotonic clock every timestamp here is on (`CLOCK_MONOTONIC`, ns:
//! comparable across processes on one host, which the tests use to check
//! true ages).

/// Nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64).saturating_mul(1_000_000_000) + t.tv_nsec as u64
}
