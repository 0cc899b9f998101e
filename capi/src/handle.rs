//! Liveness of handles: every handle the library gives out is recorded,
//! so a NULL, foreign or already-freed handle is refused with
//! `TACTILE_ERR_INVALID_HANDLE` instead of being dereferenced. (A freed
//! address that the allocator has reused for a new handle of the same kind
//! cannot be told apart; the header says so.)

use std::collections::BTreeSet;
use std::sync::Mutex;

use crate::status::{Failure, FfiResult, tactile_status};

/// Kinds of handle, so a pipeline pointer is never taken for a policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Kind {
    Pipeline,
    Policy,
    Controller,
    Synthetic,
    Camera,
    Recorder,
    Replay,
}

static LIVE: Mutex<BTreeSet<(Kind, usize)>> = Mutex::new(BTreeSet::new());

fn live() -> std::sync::MutexGuard<'static, BTreeSet<(Kind, usize)>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Gives `value` out as a handle.
pub(crate) fn register<T>(kind: Kind, value: T) -> *mut T {
    let ptr = Box::into_raw(Box::new(value));
    live().insert((kind, ptr as usize));
    ptr
}

/// The object behind a live handle.
///
/// # Safety
/// `ptr` must not be used concurrently in a way the header forbids (each
/// handle's threading rule).
pub(crate) unsafe fn get<'a, T>(kind: Kind, ptr: *mut T, what: &str) -> FfiResult<&'a mut T> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    if !live().contains(&(kind, ptr as usize)) {
        return Err(Failure::new(
            tactile_status::TACTILE_ERR_INVALID_HANDLE,
            format!(
                "{what} is not a live {kind:?} handle (freed already, or not from this library)"
            ),
        ));
    }
    // SAFETY: the pointer came from `register` (Box::into_raw) and has not
    // been released (it is still in the live set); the caller keeps to the
    // handle's threading rule, so no other reference is active.
    Ok(unsafe { &mut *ptr })
}

/// Takes a live handle back; `None` for NULL or a handle that is not live.
pub(crate) fn release<T>(kind: Kind, ptr: *mut T) -> Option<Box<T>> {
    if ptr.is_null() || !live().remove(&(kind, ptr as usize)) {
        return None;
    }
    // SAFETY: the pointer came from `register` and was live until the
    // removal just now, which only one caller can win.
    Some(unsafe { Box::from_raw(ptr) })
}
