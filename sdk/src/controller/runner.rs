//! A fixed-rate loop with absolute deadlines.
//!
//! Each period's deadline is the start time plus a whole number of
//! periods, so lateness does not accumulate (a relative sleep would drift
//! by the loop's own run time). A tick that ends after the next deadline
//! has missed it; the runner then skips to the next deadline in the future
//! rather than firing a burst of late ticks.

use std::time::Duration;

use crate::clock::{Clock, Monotonic, monotonic_ns};

/// The loop's deadlines, on a [`Clock`] (the host's monotonic clock unless
/// a test gives another).
#[derive(Debug, Clone)]
pub struct FixedRateRunner<C: Clock = Monotonic> {
    clock: C,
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
    /// Its deadline (start of its period), on the runner's clock, ns.
    pub deadline_ns: u64,
    /// When it actually started (never before the deadline), ns.
    pub start_ns: u64,
}

impl FixedRateRunner {
    /// A runner with `period` on the monotonic clock, its first tick due now.
    pub fn new(period: Duration) -> Self {
        Self::with_clock(period, Monotonic)
    }
}

impl<C: Clock> FixedRateRunner<C> {
    /// A runner with `period` on `clock`, its first tick due now.
    pub fn with_clock(period: Duration, clock: C) -> Self {
        FixedRateRunner {
            period_ns: period.as_nanos().clamp(1, u128::from(u64::MAX)) as u64,
            start_ns: clock.now_ns(),
            clock,
            next: 0,
            missed: 0,
        }
    }

    /// Ticks whose whole period passed before they could run, in all.
    pub fn missed_deadlines(&self) -> u64 {
        self.missed
    }

    /// Sleeps until the next tick's deadline and returns its timing. Never
    /// returns before the deadline, whatever the clock's sleep does.
    pub fn wait(&mut self) -> TickTiming {
        let mut deadline = self.deadline(self.next);
        let now = self.clock.now_ns();
        if now >= deadline.saturating_add(self.period_ns) {
            // Overran: count the deadlines passed, resume at the next one.
            let behind = (now - deadline) / self.period_ns;
            self.missed += behind;
            self.next += behind;
            deadline = self.deadline(self.next);
        }
        let mut start_ns = self.clock.now_ns();
        while start_ns < deadline {
            self.clock.sleep_until(deadline);
            start_ns = self.clock.now_ns();
        }
        let timing = TickTiming {
            index: self.next,
            deadline_ns: deadline,
            start_ns,
        };
        self.next += 1;
        timing
    }

    fn deadline(&self, tick: u64) -> u64 {
        self.start_ns
            .saturating_add(tick.saturating_mul(self.period_ns))
    }
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use super::*;

    /// A clock moved by hand: each sleep wakes `late_ns` after its deadline,
    /// or `early_ns` before it once if set (a spurious wake-up).
    #[derive(Default)]
    struct ManualClock {
        now: Cell<u64>,
        late_ns: Cell<u64>,
        early_ns: Cell<u64>,
        sleeps: Cell<u64>,
    }

    impl Clock for &ManualClock {
        fn now_ns(&self) -> u64 {
            self.now.get()
        }
        fn sleep_until(&self, deadline_ns: u64) {
            self.sleeps.set(self.sleeps.get() + 1);
            let wake = match self.early_ns.replace(0) {
                0 => deadline_ns + self.late_ns.get(),
                early => deadline_ns - early,
            };
            self.now.set(self.now.get().max(wake));
        }
    }

    const PERIOD: u64 = 2_000_000;

    #[test]
    fn deadlines_are_absolute_so_lateness_does_not_accumulate() {
        let clock = ManualClock::default();
        clock.now.set(10_000);
        let mut runner = FixedRateRunner::with_clock(Duration::from_nanos(PERIOD), &clock);
        // Every wake-up 300 us late, and each tick takes 1 ms: the k-th
        // tick still starts 300 us after start + k periods.
        clock.late_ns.set(300_000);
        for k in 0..100 {
            let t = runner.wait();
            assert_eq!(t.index, k);
            assert_eq!(t.deadline_ns, 10_000 + k * PERIOD);
            assert_eq!(t.start_ns, t.deadline_ns + if k == 0 { 0 } else { 300_000 });
            clock.now.set(clock.now.get() + 1_000_000);
        }
        assert_eq!(runner.missed_deadlines(), 0);
    }

    #[test]
    fn an_overrun_skips_to_the_next_deadline_and_counts_the_periods_lost() {
        let clock = ManualClock::default();
        let mut runner = FixedRateRunner::with_clock(Duration::from_nanos(PERIOD), &clock);
        assert_eq!(runner.wait().index, 0);
        // Tick 0 runs for 3.5 periods: ticks 1 and 2 never start; tick 3
        // starts at once, half a period late (late, not missed).
        clock.now.set(3 * PERIOD + PERIOD / 2);
        let t = runner.wait();
        assert_eq!(
            (t.index, t.deadline_ns, t.start_ns),
            (3, 3 * PERIOD, 3 * PERIOD + PERIOD / 2)
        );
        assert_eq!(runner.missed_deadlines(), 2);
        // Exactly one period late is a missed one too.
        clock.now.set(5 * PERIOD);
        assert_eq!(runner.wait().index, 5);
        assert_eq!(runner.missed_deadlines(), 3);
        // Back on time: no more.
        assert_eq!(runner.wait().deadline_ns, 6 * PERIOD);
        assert_eq!(runner.missed_deadlines(), 3);
    }

    #[test]
    fn a_clock_that_wakes_early_does_not_make_a_tick_early() {
        let clock = ManualClock::default();
        let mut runner = FixedRateRunner::with_clock(Duration::from_nanos(PERIOD), &clock);
        runner.wait();
        clock.early_ns.set(500_000);
        let t = runner.wait();
        assert_eq!((t.deadline_ns, t.start_ns), (PERIOD, PERIOD));
        assert_eq!(clock.sleeps.get(), 2, "slept again after the early wake-up");
    }

    /// On the host's clock, the one promise a busy machine keeps: never early.
    #[test]
    fn on_the_monotonic_clock_no_tick_starts_before_its_deadline() {
        let mut runner = FixedRateRunner::new(Duration::from_millis(1));
        for _ in 0..20 {
            let t = runner.wait();
            assert!(t.start_ns >= t.deadline_ns, "{t:?}");
        }
        eprintln!(
            "20 ticks at 1 ms: {} missed (not a failure)",
            runner.missed_deadlines()
        );
    }
}

/// The clock of a [`run_loop`]: step times are the monotonic clock less
/// `origin_ns` (the clock the frames are stamped on), and the loop ends
/// at `end_ns` on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopClock {
    /// Subtracted from [`monotonic_ns`] (0: the frames are stamped on it).
    pub origin_ns: u64,
    /// The loop's end, on the loop's clock.
    pub end_ns: u64,
}

impl LoopClock {
    /// Now, on the loop's clock.
    pub fn now_ns(&self) -> u64 {
        monotonic_ns().saturating_sub(self.origin_ns)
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

/// What [`run_loop`]'s command side did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopReport {
    /// Ticks run by this loop.
    pub ticks: u64,
    /// Deadlines missed.
    pub missed_deadlines: u64,
    /// Ticks holding at zero.
    pub held_ticks: u64,
}

/// Sets its flag when dropped (also while a panic unwinds).
struct SetOnDrop<'a>(&'a std::sync::atomic::AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Release);
    }
}

fn panicked(what: &'static str) -> crate::error::Error {
    crate::error::Error::Internal(what)
}

/// The one two-rate control loop every real-time caller runs.
///
/// A perception thread calls `perceive` until it returns `Ok(false)`, an
/// error or panics (it publishes its answers into the slot it is given);
/// this thread runs `command` at the robot's rate on absolute deadlines
/// with the newest answer, and calls `after_tick` after each tick. The loop
/// ends at the clock's end, when `stop` is set (Ctrl-C), when the
/// perception thread ends for any reason, or on the first error or panic
/// of a tick.
///
/// On every exit path the robot is sent a stop first (also when the
/// perception thread could not start, or panicked), then the perception
/// thread is told to end and joined, then the flight log is frozen as a
/// fault's (ending with the stop, see [`super::CommandStage::fault_log`])
/// and the first failure is returned: the command side's, else the stop's,
/// else the perception side's.
///
/// Errors: whatever a tick, the stop or `perceive` returned;
/// [`crate::error::Error::Internal`] for a panic or a thread that did not
/// start.
pub fn run_loop<F, A>(
    mut perceive: F,
    command: &mut super::CommandStage,
    embodiment: &mut dyn crate::embodiment::Embodiment,
    clock: LoopClock,
    stop: &std::sync::atomic::AtomicBool,
    mut after_tick: A,
) -> crate::error::Result<LoopReport>
where
    F: FnMut(&super::LatestValue<super::TactileVelocity>) -> crate::error::Result<bool> + Send,
    A: FnMut(
        &super::StepReport,
        &mut dyn crate::embodiment::Embodiment,
    ) -> crate::error::Result<()>,
{
    use std::panic::{AssertUnwindSafe, catch_unwind};
    use std::sync::atomic::{AtomicBool, Ordering};

    let latest = super::LatestValue::new();
    let done = AtomicBool::new(false);
    let perception_ended = AtomicBool::new(false);
    let period = Duration::from_secs_f64(command.period_s());
    let ticks_before = command.ticks();
    std::thread::scope(|scope| {
        let perception_thread = if crate::fault_injection::fails_to_start() {
            Err(std::io::Error::other("injected: the thread fails to start"))
        } else {
            std::thread::Builder::new()
                .name("tactile-perceive".into())
                .spawn_scoped(scope, || {
                    let _ended = SetOnDrop(&perception_ended);
                    while !done.load(Ordering::Acquire) {
                        if !perceive(&latest)? {
                            break;
                        }
                    }
                    Ok(())
                })
        };
        let mut runner = FixedRateRunner::new(period);
        let mut held = 0u64;
        let commanded = catch_unwind(AssertUnwindSafe(|| -> crate::error::Result<()> {
            if perception_thread.is_err() {
                return Ok(());
            }
            while !stop.load(Ordering::Relaxed) && !perception_ended.load(Ordering::Acquire) {
                runner.wait();
                // The answer before the time: a frame published in between
                // is never "from the future".
                let answer = latest.latest();
                let now = clock.now_ns();
                if now >= clock.end_ns {
                    break;
                }
                let report = command.step(answer, now, embodiment)?;
                held += u64::from(report.hold != super::Hold::None);
                after_tick(&report, embodiment)?;
            }
            Ok(())
        }))
        .unwrap_or_else(|_| Err(panicked("a command tick panicked")));
        // Stop first: the perception thread may be mid-frame for a while.
        let stopped = catch_unwind(AssertUnwindSafe(|| command.stop(embodiment)))
            .unwrap_or_else(|_| Err(panicked("the embodiment's stop panicked")));
        done.store(true, Ordering::Release);
        let perceived = match perception_thread {
            Ok(handle) => handle
                .join()
                .unwrap_or_else(|_| Err(panicked("the perception thread panicked"))),
            Err(_) => Err(panicked("cannot start the perception thread")),
        };
        if commanded.is_err() || stopped.is_err() || perceived.is_err() {
            command.freeze_fault_log();
        }
        commanded?;
        stopped?;
        perceived?;
        Ok(LoopReport {
            ticks: command.ticks() - ticks_before,
            missed_deadlines: runner.missed_deadlines(),
            held_ticks: held,
        })
    })
}

/// Runs the controller in real time for `duration` (or until `stop` is
/// set): a perception thread reads synchronised pairs at the cameras' rate
/// and publishes the policy's answers; this thread commands the robot at
/// its rate on absolute deadlines with the newest answer ([`run_loop`]).
/// The robot is stopped at the end, and first on any error or panic.
///
/// The sensors' timestamps must be on [`crate::clock::monotonic_ns`]
/// (cameras are; synthetic sensors with a real-time origin are).
///
/// Errors: as [`run_loop`]; a failed sensor read is not one (the command
/// side ramps to zero and the reads go on).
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
    let mut frames = 0u64;
    let mut sensor_errors = 0u64;
    let mut last_capture_ns = 0u64;
    let clock = LoopClock {
        origin_ns: 0,
        end_ns: monotonic_ns().saturating_add(duration.as_nanos() as u64),
    };
    let looped = run_loop(
        |latest| {
            match sensors.read() {
                Ok(pair) => {
                    let answer = perception.run(pair);
                    last_capture_ns = answer.capture_ns;
                    latest.publish(answer);
                    frames += 1;
                }
                Err(e) => {
                    // Say so at once (the command stage ramps down), with
                    // the newest capture time: the answer is no newer.
                    latest.publish(super::TactileVelocity {
                        tool: None,
                        capture_ns: last_capture_ns,
                        error: Some(e.kind()),
                    });
                    sensor_errors += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            Ok(true)
        },
        command,
        embodiment,
        clock,
        stop,
        |_, _| Ok(()),
    )?;
    let (p, q) = perception.latencies();
    Ok(RealtimeReport {
        command_ticks: command.ticks(),
        missed_deadlines: looped.missed_deadlines,
        frames,
        sensor_errors,
        held_ticks: looped.held_ticks,
        telemetry: super::TelemetryReport {
            perception: p.stats(),
            policy: q.stats(),
            command: command.latency().stats(),
        },
    })
}
