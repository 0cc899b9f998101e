//! A fixed-rate loop with absolute deadlines.
//!
//! Each period's deadline is the start time plus a whole number of
//! periods, so lateness does not accumulate (a relative sleep would drift
//! by the loop's own run time). A tick that ends after the next deadline
//! has missed it; the runner then skips to the next deadline in the future
//! rather than firing a burst of late ticks.

use std::time::Duration;

use crate::clock::monotonic_ns;

/// The loop's clock and sleeping.
#[derive(Debug, Clone)]
pub struct FixedRateRunner {
    period_ns: u64,
    start_ns: u64,
    /// Index of the next tick.
    next: u64,
    missed: u64,
}

/// One tick's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickTiming {
    /// Tick index.
    pub index: u64,
    /// Its deadline (start of its period), monotonic ns.
    pub deadline_ns: u64,
    /// When it actually started, monotonic ns.
    pub start_ns: u64,
}

impl FixedRateRunner {
    /// A runner with `period`, its first tick due now.
    pub fn new(period: Duration) -> Self {
        FixedRateRunner {
            period_ns: period.as_nanos().max(1) as u64,
            start_ns: monotonic_ns(),
            next: 0,
            missed: 0,
        }
    }

    /// Ticks whose period was overrun, in all.
    pub fn missed_deadlines(&self) -> u64 {
        self.missed
    }

    /// Sleeps until the next tick's deadline and returns its timing.
    pub fn wait(&mut self) -> TickTiming {
        let mut deadline = self.start_ns + self.next * self.period_ns;
        let now = monotonic_ns();
        if now >= deadline + self.period_ns {
            // Overran: count the deadlines passed, resume at the next one.
            let behind = (now - deadline) / self.period_ns;
            self.missed += behind;
            self.next += behind;
            deadline = self.start_ns + self.next * self.period_ns;
        }
        sleep_until(deadline);
        let timing = TickTiming {
            index: self.next,
            deadline_ns: deadline,
            start_ns: monotonic_ns(),
        };
        self.next += 1;
        timing
    }
}

/// Sleeps until the monotonic clock reads `deadline_ns` (absolute: a late
/// wake-up does not push later ticks back).
fn sleep_until(deadline_ns: u64) {
    let ts = rustix::time::Timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as _,
        tv_nsec: (deadline_ns % 1_000_000_000) as _,
    };
    loop {
        match rustix::thread::clock_nanosleep_absolute(rustix::thread::ClockId::Monotonic, &ts) {
            Err(rustix::io::Errno::INTR) => continue,
            _ => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_absolute_and_overruns_are_counted() {
        let mut runner = FixedRateRunner::new(Duration::from_millis(2));
        let first = runner.wait();
        for k in 1..5 {
            let t = runner.wait();
            assert_eq!(t.index, k);
            assert_eq!(t.deadline_ns, first.deadline_ns + k * 2_000_000);
            assert!(t.start_ns >= t.deadline_ns);
        }
        assert_eq!(runner.missed_deadlines(), 0);
        // Overrun by three periods or more: at least two deadlines missed.
        std::thread::sleep(Duration::from_millis(7));
        let late = runner.wait();
        assert!(
            runner.missed_deadlines() >= 2,
            "missed {}",
            runner.missed_deadlines()
        );
        assert!(late.deadline_ns > first.deadline_ns + 5 * 2_000_000);
    }
}

/// What a real-time run did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RealtimeReport {
    /// Command ticks run.
    pub command_ticks: u64,
    /// Command deadlines missed (the loop overran its period).
    pub missed_deadlines: u64,
    /// Frame pairs perceived.
    pub frames: u64,
    /// Sensor reads that failed.
    pub sensor_errors: u64,
    /// Ticks spent holding at zero (stale, fault).
    pub held_ticks: u64,
    /// Latency of every stage.
    pub telemetry: super::TelemetryReport,
}

/// Runs the controller in real time for `duration` (or until `stop` is
/// set): a perception thread reads synchronised pairs at the cameras' rate
/// and publishes the policy's answers; this thread commands the robot at
/// its rate on absolute deadlines with the newest answer. The robot is
/// stopped at the end, and on any command error.
///
/// The sensors' timestamps must be on [`crate::clock::monotonic_ns`]
/// (cameras are; synthetic sensors with a real-time origin are).
///
/// Errors: the embodiment refused a command (after stopping it).
pub fn run_realtime<P, L, R>(
    perception: &mut super::PerceptionStage<P>,
    sensors: &mut crate::sensor::SensorPair<L, R>,
    command: &mut super::CommandStage,
    embodiment: &mut dyn crate::embodiment::Embodiment,
    duration: Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> crate::error::Result<RealtimeReport>
where
    P: crate::policy::Policy,
    L: crate::sensor::TactileSensor,
    R: crate::sensor::TactileSensor,
{
    use std::sync::atomic::{AtomicU64, Ordering};

    let latest = super::LatestValue::new();
    let done = std::sync::atomic::AtomicBool::new(false);
    let frames = AtomicU64::new(0);
    let sensor_errors = AtomicU64::new(0);
    let period = Duration::from_secs_f64(command.period_s());
    let end_ns = monotonic_ns() + duration.as_nanos() as u64;
    std::thread::scope(|scope| {
        let perception_thread = std::thread::Builder::new()
            .name("tactile-perceive".into())
            .spawn_scoped(scope, || {
                while !done.load(Ordering::Relaxed) {
                    match sensors.read() {
                        Ok(pair) => {
                            latest.publish(perception.run(pair));
                            frames.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            // Say so at once; the command stage ramps down.
                            latest.publish(super::TactileVelocity {
                                tool: None,
                                capture_ns: monotonic_ns(),
                                error: Some(e.kind()),
                            });
                            sensor_errors.fetch_add(1, Ordering::Relaxed);
                            std::thread::sleep(Duration::from_millis(10));
                        }
                    }
                }
            });
        let mut runner = FixedRateRunner::new(period);
        let mut held = 0u64;
        let mut result = Ok(());
        while !stop.load(Ordering::Relaxed) && monotonic_ns() < end_ns {
            let tick = runner.wait();
            match command.step(latest.latest(), tick.start_ns, embodiment) {
                Ok(report) => held += u64::from(report.hold != super::Hold::None),
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        done.store(true, Ordering::Relaxed);
        let stopped = command.stop(embodiment);
        let joined = match perception_thread {
            Ok(handle) => handle
                .join()
                .map_err(|_| crate::error::Error::Internal("the perception thread panicked")),
            Err(_) => Err(crate::error::Error::Internal(
                "cannot start the perception thread",
            )),
        };
        result?;
        stopped?;
        joined?;
        Ok((held, runner.missed_deadlines()))
    })
    .map(|(held, missed)| {
        let (p, q) = perception.latencies();
        RealtimeReport {
            command_ticks: command.ticks(),
            missed_deadlines: missed,
            frames: frames.load(Ordering::Relaxed),
            sensor_errors: sensor_errors.load(Ordering::Relaxed),
            held_ticks: held,
            telemetry: super::TelemetryReport {
                perception: p.stats(),
                policy: q.stats(),
                command: command.latency().stats(),
            },
        }
    })
}
