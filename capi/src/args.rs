//! Checked access to what C hands in: buffers, strings, size-prefixed
//! options structs.

use std::ffi::{CStr, c_char};

use crate::status::{Failure, FfiResult, tactile_status};

/// A read-only buffer of exactly `len` elements.
///
/// # Safety
/// `ptr` must point to `len` readable elements (or be NULL, refused).
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, len: usize, what: &str) -> FfiResult<&'a [T]> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: non-NULL, and the caller promises `len` readable elements.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// A writable buffer of `len` elements.
///
/// # Safety
/// `ptr` must point to `len` writable elements (or be NULL, refused).
pub(crate) unsafe fn slice_mut<'a, T>(
    ptr: *mut T,
    len: usize,
    what: &str,
) -> FfiResult<&'a mut [T]> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: non-NULL, and the caller promises `len` writable elements.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, len) })
}

/// One value to write to.
///
/// # Safety
/// `ptr` must be valid for a write of `T` (or be NULL, refused).
pub(crate) unsafe fn out<'a, T>(ptr: *mut T, what: &str) -> FfiResult<&'a mut T> {
    // SAFETY: as the caller promises; NULL is checked.
    unsafe { ptr.as_mut() }.ok_or_else(|| Failure::null(what))
}

/// A NUL-terminated UTF-8 string.
///
/// # Safety
/// `ptr` must be a valid NUL-terminated string (or NULL, refused).
pub(crate) unsafe fn string<'a>(ptr: *const c_char, what: &str) -> FfiResult<&'a str> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: non-NULL and NUL-terminated as the caller promises.
    unsafe { CStr::from_ptr(ptr) }.to_str().map_err(|_| {
        Failure::new(
            tactile_status::TACTILE_ERR_INVALID_ARGUMENT,
            format!("{what} is not UTF-8"),
        )
    })
}

/// Options structs start with their own size, so they can grow: an older
/// caller's smaller struct is read as far as it goes and the rest takes
/// its default; a newer caller's larger struct is read as far as this
/// version knows.
///
/// # Safety
/// `ptr` must point to a struct whose first field is a `u32` holding its
/// size in bytes, readable for that many bytes (or be NULL, refused).
pub(crate) unsafe fn options<T: Copy>(ptr: *const T, default: T, what: &str) -> FfiResult<T> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: the first field is a u32 (the size) and the pointer is
    // readable for at least that.
    let size = unsafe { (ptr as *const u32).read_unaligned() } as usize;
    if size < std::mem::size_of::<u32>() * 2 {
        return Err(Failure::new(
            tactile_status::TACTILE_ERR_INVALID_ARGUMENT,
            format!(
                "{what}: struct_size {size} is too small; initialise it with its _default function"
            ),
        ));
    }
    let mut value = default;
    let n = size.min(std::mem::size_of::<T>());
    // SAFETY: both regions are valid for `n` bytes (the caller's by its
    // stated size, ours by the type's), and do not overlap.
    unsafe { std::ptr::copy_nonoverlapping(ptr as *const u8, &mut value as *mut T as *mut u8, n) };
    Ok(value)
}
