//! A mutex and a condition variable that tell valgrind's race detectors
//! (Helgrind, DRD) what they order.
//!
//! std's locks are futexes, which those tools cannot see: without this,
//! every hand-over between the perception thread, the command thread and
//! the pipeline's worker reads as a data race, and a real race would drown
//! among them. Each lock is a `happens-before` edge on the mutex's address
//! (valgrind's `ANNOTATE_HAPPENS_BEFORE`/`_AFTER`, which both tools take).
//! Outside valgrind an annotation is six register instructions that change
//! nothing, so the build checked under valgrind (`make test` runs the
//! two-thread C test under Helgrind) is the build shipped.

use std::ops::{Deref, DerefMut};
use std::sync::{LockResult, PoisonError};

/// `_VG_USERREQ__HG_USERSO_SEND_PRE` (helgrind.h), which drd.h shares as
/// `VG_USERREQ__DRD_ANNOTATE_HAPPENS_BEFORE`: `'H' 'G'` << 16 + 256 + 33.
const HAPPENS_BEFORE: usize = 0x4847_0121;
/// `_VG_USERREQ__HG_USERSO_RECV_POST` / `VG_USERREQ__DRD_ANNOTATE_HAPPENS_AFTER`.
const HAPPENS_AFTER: usize = 0x4847_0122;

/// A valgrind client request with one argument (its answer is ignored).
#[inline(always)]
fn client_request(request: usize, arg: usize) {
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    {
        let args: [usize; 6] = [request, arg, 0, 0, 0, 0];
        #[allow(unsafe_code)]
        // SAFETY: valgrind's client-request sequence for amd64 (valgrind.h,
        // VALGRIND_DO_CLIENT_REQUEST_EXPR). Natively it does nothing: the
        // four rotations turn rdi by 128 bits in all (declared clobbered
        // anyway), `xchg rbx, rbx` swaps a register with itself, and rdx
        // (the answer, declared clobbered) keeps its value. Under valgrind
        // the tool reads the six words at rax, which live until the end of
        // this block, and writes its answer into rdx. No stack is used.
        unsafe {
            std::arch::asm!(
                "rol rdi, 3",
                "rol rdi, 13",
                "rol rdi, 61",
                "rol rdi, 51",
                "xchg rbx, rbx",
                in("rax") args.as_ptr(),
                inout("rdx") 0usize => _,
                inout("rdi") 0usize => _,
                options(nostack),
            );
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
    let _ = (request, arg);
}

/// `std::sync::Mutex`, with each unlock a happens-before edge to the next
/// lock for valgrind's race detectors.
#[derive(Debug, Default)]
pub struct Mutex<T> {
    inner: std::sync::Mutex<T>,
}

/// The guard of a [`Mutex`].
#[derive(Debug)]
pub struct MutexGuard<'a, T> {
    // Fields drop in order: the edge is announced before the unlock.
    release: Release,
    inner: std::sync::MutexGuard<'a, T>,
}

/// Announces the happens-before edge of an unlock when dropped.
#[derive(Debug)]
struct Release(usize);

impl Drop for Release {
    fn drop(&mut self) {
        client_request(HAPPENS_BEFORE, self.0);
    }
}

impl<T> Mutex<T> {
    /// A mutex holding `value`.
    pub const fn new(value: T) -> Self {
        Mutex {
            inner: std::sync::Mutex::new(value),
        }
    }

    fn tag(&self) -> usize {
        &self.inner as *const std::sync::Mutex<T> as usize
    }

    fn acquired<'a>(&self, inner: std::sync::MutexGuard<'a, T>) -> MutexGuard<'a, T> {
        client_request(HAPPENS_AFTER, self.tag());
        MutexGuard {
            release: Release(self.tag()),
            inner,
        }
    }

    /// Locks, as `std::sync::Mutex::lock` (poisoned if a holder panicked).
    pub fn lock(&self) -> LockResult<MutexGuard<'_, T>> {
        match self.inner.lock() {
            Ok(g) => Ok(self.acquired(g)),
            Err(poisoned) => Err(PoisonError::new(self.acquired(poisoned.into_inner()))),
        }
    }

    /// Whether a holder panicked.
    pub fn is_poisoned(&self) -> bool {
        self.inner.is_poisoned()
    }
}

impl<T> Deref for MutexGuard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.inner
    }
}

impl<T> DerefMut for MutexGuard<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.inner
    }
}

/// `std::sync::Condvar` for a [`Mutex`].
#[derive(Debug, Default)]
pub struct Condvar {
    inner: std::sync::Condvar,
}

impl Condvar {
    /// A condition variable.
    pub const fn new() -> Self {
        Condvar {
            inner: std::sync::Condvar::new(),
        }
    }

    /// Unlocks, waits for a notification (or a spurious wake-up) and locks
    /// again, as `std::sync::Condvar::wait`.
    pub fn wait<'a, T>(&self, guard: MutexGuard<'a, T>) -> LockResult<MutexGuard<'a, T>> {
        let MutexGuard { release, inner } = guard;
        let tag = release.0;
        drop(release);
        let relock = |inner| {
            client_request(HAPPENS_AFTER, tag);
            MutexGuard {
                release: Release(tag),
                inner,
            }
        };
        match self.inner.wait(inner) {
            Ok(g) => Ok(relock(g)),
            Err(poisoned) => Err(PoisonError::new(relock(poisoned.into_inner()))),
        }
    }

    /// As [`Condvar::wait`], giving up after `timeout` (as
    /// `std::sync::Condvar::wait_timeout`; the flag says it timed out).
    pub fn wait_timeout<'a, T>(
        &self,
        guard: MutexGuard<'a, T>,
        timeout: std::time::Duration,
    ) -> LockResult<(MutexGuard<'a, T>, bool)> {
        let MutexGuard { release, inner } = guard;
        let tag = release.0;
        drop(release);
        let relock = |inner| {
            client_request(HAPPENS_AFTER, tag);
            MutexGuard {
                release: Release(tag),
                inner,
            }
        };
        match self.inner.wait_timeout(inner, timeout) {
            Ok((g, t)) => Ok((relock(g), t.timed_out())),
            Err(poisoned) => {
                let (g, t) = poisoned.into_inner();
                Err(PoisonError::new((relock(g), t.timed_out())))
            }
        }
    }

    /// Wakes every waiter.
    pub fn notify_all(&self) {
        self.inner.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mutex_orders_two_threads_and_survives_a_panicking_holder() {
        let m = std::sync::Arc::new(Mutex::new(0u64));
        let cv = std::sync::Arc::new(Condvar::new());
        let (m2, cv2) = (m.clone(), cv.clone());
        let t = std::thread::spawn(move || {
            for _ in 0..1000 {
                *m2.lock().unwrap() += 1;
            }
            cv2.notify_all();
        });
        let mut g = m.lock().unwrap();
        while *g < 1000 {
            g = cv.wait(g).unwrap();
        }
        drop(g);
        t.join().unwrap();
        assert_eq!(*m.lock().unwrap(), 1000);
        let m3 = m.clone();
        let _ = std::thread::spawn(move || {
            let _g = m3.lock().unwrap();
            panic!("a holder panics");
        })
        .join();
        assert!(m.is_poisoned());
        assert_eq!(*m.lock().unwrap_or_else(|e| e.into_inner()), 1000);
    }
}
