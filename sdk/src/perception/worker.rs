//! A thread that processes one job at a time, handed over and back by value.
//!
//! The hand-over is a mutex-guarded pair of slots and a condition variable,
//! so a round trip moves two pointers and never allocates. (It used to be a
//! pair of `std::sync::mpsc` channels, which allocate lazily the first time
//! a thread blocks on one, or when a waiter list grows: a warm tick could
//! allocate once in a few runs.)

use std::sync::Arc;

use crate::sync::{Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use crate::error::{Error, Result};

struct Slots<J> {
    /// A job waiting for the thread.
    job: Option<Box<J>>,
    /// A finished job waiting for its owner.
    done: Option<Box<J>>,
    /// The owner is gone: the thread ends.
    shutdown: bool,
    /// The thread is running (false once it ended, even by a panic).
    alive: bool,
}

struct Shared<J> {
    slots: Mutex<Slots<J>>,
    changed: Condvar,
}

impl<J> Shared<J> {
    fn lock(&self) -> MutexGuard<'_, Slots<J>> {
        // A panic inside `work` happens outside the lock; a poisoned lock
        // still holds consistent slots.
        self.slots.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Marks the thread dead however it ends, so `wait` cannot hang.
struct AliveGuard<J>(Arc<Shared<J>>);

impl<J> Drop for AliveGuard<J> {
    fn drop(&mut self) {
        let mut slots = self.0.lock();
        slots.alive = false;
        // Notified under the lock, here and below, so the condition
        // variable's own counter is ordered by the lock too (DRD checks it).
        self.0.changed.notify_all();
        drop(slots);
    }
}

pub(crate) struct Worker<J: Send + 'static> {
    shared: Arc<Shared<J>>,
    handle: Option<JoinHandle<()>>,
}

const STOPPED: Error = Error::Internal("perception worker stopped");

impl<J: Send + 'static> Worker<J> {
    /// Starts a thread named `name` that runs `work` on every job it gets.
    pub(crate) fn spawn(name: &str, work: fn(&mut J)) -> Result<Self> {
        let shared = Arc::new(Shared {
            slots: Mutex::new(Slots {
                job: None,
                done: None,
                shutdown: false,
                alive: true,
            }),
            changed: Condvar::new(),
        });
        let thread_shared = shared.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                let guard = AliveGuard(thread_shared);
                let shared = &guard.0;
                loop {
                    let mut job = {
                        let mut slots = shared.lock();
                        loop {
                            if slots.shutdown {
                                return;
                            }
                            if let Some(job) = slots.job.take() {
                                break job;
                            }
                            slots = shared
                                .changed
                                .wait(slots)
                                .unwrap_or_else(|e| e.into_inner());
                        }
                    };
                    work(&mut job);
                    let mut slots = shared.lock();
                    slots.done = Some(job);
                    shared.changed.notify_all();
                    drop(slots);
                }
            })
            .map_err(|_| Error::Internal("cannot start the perception worker thread"))?;
        Ok(Worker {
            shared,
            handle: Some(handle),
        })
    }

    /// Hands `job` to the thread. On failure the job is lost with the thread.
    pub(crate) fn submit(&self, job: Box<J>) -> Result<()> {
        let mut slots = self.shared.lock();
        if !slots.alive || slots.job.is_some() {
            return Err(STOPPED);
        }
        slots.job = Some(job);
        self.shared.changed.notify_all();
        drop(slots);
        Ok(())
    }

    /// Waits for the job submitted last.
    pub(crate) fn wait(&self) -> Result<Box<J>> {
        let mut slots = self.shared.lock();
        loop {
            if let Some(job) = slots.done.take() {
                return Ok(job);
            }
            if !slots.alive {
                return Err(STOPPED);
            }
            slots = self
                .shared
                .changed
                .wait(slots)
                .unwrap_or_else(|e| e.into_inner());
        }
    }
}

impl<J: Send + 'static> Drop for Worker<J> {
    fn drop(&mut self) {
        let mut slots = self.shared.lock();
        slots.shutdown = true;
        self.shared.changed.notify_all();
        drop(slots);
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_go_round_trip_in_order() {
        let worker = Worker::spawn("test-worker", |n: &mut u64| *n *= 2).unwrap();
        let mut job = Box::new(1u64);
        for _ in 0..10 {
            worker.submit(job).unwrap();
            job = worker.wait().unwrap();
        }
        assert_eq!(*job, 1024);
    }

    #[test]
    fn a_panicking_job_is_an_error_not_a_hang() {
        let worker = Worker::spawn("test-worker", |_: &mut u64| panic!("job failed")).unwrap();
        worker.submit(Box::new(1)).unwrap();
        assert!(worker.wait().is_err());
        assert!(worker.submit(Box::new(2)).is_err());
    }
}
