//! A thread that processes one job at a time, handed over and back by value.
//!
//! Jobs travel as `Box`es through rendezvous-sized channels, so once the
//! first job has been through, a round trip moves two pointers and allocates
//! nothing.

use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use crate::error::{Error, Result};

pub(crate) struct Worker<J: Send + 'static> {
    to_worker: Option<SyncSender<Box<J>>>,
    from_worker: Receiver<Box<J>>,
    handle: Option<JoinHandle<()>>,
}

impl<J: Send + 'static> Worker<J> {
    /// Starts a thread named `name` that runs `work` on every job it gets.
    pub(crate) fn spawn(name: &str, work: fn(&mut J)) -> Result<Self> {
        let (to_worker, jobs) = sync_channel::<Box<J>>(1);
        let (done, from_worker) = sync_channel::<Box<J>>(1);
        let handle = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                for mut job in jobs {
                    work(&mut job);
                    if done.send(job).is_err() {
                        break;
                    }
                }
            })
            .map_err(|_| Error::Internal("cannot start the perception worker thread"))?;
        Ok(Worker {
            to_worker: Some(to_worker),
            from_worker,
            handle: Some(handle),
        })
    }

    /// Hands `job` to the thread. On failure the job is lost with the thread.
    pub(crate) fn submit(&self, job: Box<J>) -> Result<()> {
        self.to_worker
            .as_ref()
            .ok_or(Error::Internal("perception worker stopped"))?
            .send(job)
            .map_err(|_| Error::Internal("perception worker stopped"))
    }

    /// Waits for the job submitted last.
    pub(crate) fn wait(&self) -> Result<Box<J>> {
        self.from_worker
            .recv()
            .map_err(|_| Error::Internal("perception worker stopped"))
    }
}

impl<J: Send + 'static> Drop for Worker<J> {
    fn drop(&mut self) {
        // Closing the job channel ends the thread's loop.
        self.to_worker = None;
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}
