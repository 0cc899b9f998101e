//! Checked access to what C hands in: buffers, strings, size-prefixed
//! options structs.

use std::ffi::{CStr, c_char};

use crate::status::{Failure, FfiResult};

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
            crate::status::TACTILE_ERR_INVALID_ARGUMENT,
            format!("{what} is not UTF-8"),
        )
    })
}

/// Options structs start with their own size, so they can grow. This
/// library takes a `struct_size` of at least its own `sizeof` (the first
/// released size: 0.x structs are not frozen yet) and reads that much; a
/// larger one (a caller built against a newer header) is taken only when
/// every byte this version does not know is zero, so no setting the caller
/// made is silently ignored.
///
/// # Safety
/// `ptr` must point to a struct whose first field is a `u32` holding its
/// size in bytes, readable for that many bytes (or be NULL, refused).
pub(crate) unsafe fn options<T: Copy>(ptr: *const T, default: T, what: &str) -> FfiResult<T> {
    // SAFETY: as the caller promises.
    unsafe { options_since(ptr, default, &[], what) }
}

/// As [`options`], for a struct that grew after its first release: a
/// `struct_size` equal to one of the `released` earlier sizes (each the
/// offset of the first field added after it) is taken too, and the fields
/// beyond it keep `default`'s values. So a caller built against an older
/// header keeps working.
///
/// # Safety
/// As [`options`].
pub(crate) unsafe fn options_since<T: Copy>(
    ptr: *const T,
    default: T,
    released: &[usize],
    what: &str,
) -> FfiResult<T> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: the first field is a u32 (the size) and the pointer is
    // readable for at least that.
    let size = unsafe { (ptr as *const u32).read_unaligned() } as usize;
    let ours = std::mem::size_of::<T>();
    let invalid = |m: String| Failure::new(crate::status::TACTILE_ERR_INVALID_ARGUMENT, m);
    if size < ours && released.contains(&size) {
        let mut value = default;
        // SAFETY: the caller's struct is readable for `size` bytes (its
        // stated size), ours for `ours` > `size`; `size` ends at a field
        // boundary of `T` (an earlier release's size), and they do not overlap.
        unsafe {
            std::ptr::copy_nonoverlapping(ptr as *const u8, &mut value as *mut T as *mut u8, size)
        };
        return Ok(value);
    }
    if size < ours {
        return Err(invalid(format!(
            "{what}: struct_size {size} is below this library's {ours}; initialise it with \
             its _default function"
        )));
    }
    if size > ours {
        // SAFETY: readable for `size` bytes, as the caller promises.
        let tail = unsafe { std::slice::from_raw_parts((ptr as *const u8).add(ours), size - ours) };
        if let Some(k) = tail.iter().position(|&b| b != 0) {
            return Err(invalid(format!(
                "{what}: struct_size {size}, but this library knows {ours} bytes and byte {} \
                 beyond them is set: a field of a newer header this library cannot honour",
                ours + k
            )));
        }
    }
    let mut value = default;
    // SAFETY: both regions are valid for `ours` bytes (the caller's by its
    // stated size, ours by the type's), and do not overlap.
    unsafe {
        std::ptr::copy_nonoverlapping(ptr as *const u8, &mut value as *mut T as *mut u8, ours)
    };
    Ok(value)
}

/// A nested options struct passed by pointer: NULL takes `default`, else
/// as [`options`] (its own `struct_size`, so each one can grow).
///
/// # Safety
/// As [`options`], except that NULL is allowed.
pub(crate) unsafe fn options_or<T: Copy>(ptr: *const T, default: T, what: &str) -> FfiResult<T> {
    if ptr.is_null() {
        return Ok(default);
    }
    // SAFETY: as the caller promises; non-NULL.
    unsafe { options(ptr, default, what) }
}
