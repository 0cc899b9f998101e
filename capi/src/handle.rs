//! Liveness of handles: every handle the library gives out is recorded,
//! so a NULL, foreign or already-freed handle is refused with
//! `TACTILE_ERR_INVALID_HANDLE` instead of being dereferenced. (A freed
//! address that the allocator has reused for a new handle of the same kind
//! cannot be told apart; the header says so.)

use std::collections::BTreeSet;
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};

use crate::status::{Failure, FfiResult};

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

/// The live set. Lookups take it shared, so the two threads of a
/// controller (feed and step) never wait for each other here; only making
/// and freeing a handle takes it exclusively.
static LIVE: RwLock<BTreeSet<(Kind, usize)>> = RwLock::new(BTreeSet::new());

fn live() -> RwLockReadGuard<'static, BTreeSet<(Kind, usize)>> {
    LIVE.read().unwrap_or_else(|e| e.into_inner())
}

fn live_mut() -> RwLockWriteGuard<'static, BTreeSet<(Kind, usize)>> {
    LIVE.write().unwrap_or_else(|e| e.into_inner())
}

/// Gives `value` out as a handle.
pub(crate) fn register<T>(kind: Kind, value: T) -> *mut T {
    let ptr = Box::into_raw(Box::new(value));
    live_mut().insert((kind, ptr as usize));
    ptr
}

fn check_live<T>(kind: Kind, ptr: *const T, what: &str) -> FfiResult {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    if !live().contains(&(kind, ptr as usize)) {
        return Err(Failure::new(
            crate::status::TACTILE_ERR_INVALID_HANDLE,
            format!(
                "{what} is not a live {kind:?} handle (freed already, or not from this library)"
            ),
        ));
    }
    Ok(())
}

/// The object behind a live handle, for a call that may mutate it.
///
/// # Safety
/// No other call may use the handle at the same time (the handle's
/// threading rule: one call at a time).
pub(crate) unsafe fn get<'a, T>(kind: Kind, ptr: *mut T, what: &str) -> FfiResult<&'a mut T> {
    check_live(kind, ptr, what)?;
    // SAFETY: the pointer came from `register` (Box::into_raw) and has not
    // been released (it is still in the live set); the caller keeps to the
    // handle's threading rule, so no other reference is active.
    Ok(unsafe { &mut *ptr })
}

/// The object behind a live handle, for a call that only reads it.
///
/// # Safety
/// No call may mutate or free the handle meanwhile (the handle's threading
/// rule).
pub(crate) unsafe fn get_ref<'a, T>(kind: Kind, ptr: *const T, what: &str) -> FfiResult<&'a T> {
    check_live(kind, ptr, what)?;
    // SAFETY: as in `get`; only a shared reference is made.
    Ok(unsafe { &*ptr })
}

/// The object behind a live handle, shared: for a type whose parts two
/// threads may use at once (each behind its own lock), so that two calls
/// never hold two `&mut` to it.
///
/// # Safety
/// No call may free the handle or take it with [`get`] meanwhile.
pub(crate) unsafe fn get_shared<'a, T: Sync>(
    kind: Kind,
    ptr: *const T,
    what: &str,
) -> FfiResult<&'a T> {
    // SAFETY: as the caller promises; `T: Sync`, so the shared references
    // of two threads are sound.
    unsafe { get_ref(kind, ptr, what) }
}

/// Takes a live handle back; `None` for NULL or a handle that is not live.
pub(crate) fn release<T>(kind: Kind, ptr: *mut T) -> Option<Box<T>> {
    if ptr.is_null() || !live_mut().remove(&(kind, ptr as usize)) {
        return None;
    }
    // SAFETY: the pointer came from `register` and was live until the
    // removal just now, which only one caller can win.
    Some(unsafe { Box::from_raw(ptr) })
}
