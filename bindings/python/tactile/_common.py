"""What the wrapper classes share: owning a native handle, and handing numpy
arrays to C without copies where their layout allows."""

import ctypes
import threading

import numpy as np

from . import _native, errors


class Owned:
    """Owns one native handle: freed exactly once, by close(), by leaving a
    `with` block, or by the garbage collector as a safety net.

    Calls on the handle hold `_lock`, so two Python threads sharing an
    object are serialised (the library allows one call at a time per
    handle) and close() never frees a handle another thread is using.
    """

    _free_function = ""  # the tactile_*_free that releases this kind of handle

    def __init__(self, handle):
        self._lock = threading.Lock()
        self._handle = handle
        self._gone = f"this {type(self).__name__} is closed"

    def _live(self):
        """The handle; raises InvalidHandleError once it is gone. Call with `_lock` held."""
        if self._handle is None:
            raise errors.closed(self._gone)
        return self._handle

    def _release(self, reason):
        """Gives up the handle without freeing it (its ownership moved elsewhere)."""
        with self._lock:
            handle = self._live()
            self._handle = None
            self._gone = reason
        return handle

    @property
    def closed(self):
        """True once close() ran or the handle was handed over."""
        return self._handle is None

    def close(self):
        """Frees the handle; calling it again does nothing."""
        with self._lock:
            handle, self._handle = self._handle, None
            if handle is not None:
                getattr(_native.lib(), self._free_function)(handle)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        # A half-constructed object has no handle; at interpreter shutdown
        # the module state may already be gone, and there is nothing to report.
        if getattr(self, "_handle", None) is not None:
            try:
                self.close()
            except Exception:
                pass


def choice(name, value, options):
    """The header constant for one of a few named options, or a ValueError listing them."""
    try:
        return options[value]
    except (KeyError, TypeError):
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}, not {value!r}") from None


def image_pointer(image, rows, cols, name):
    """(array, pointer) for an HxWx3 uint8 RGB image: the caller's own
    buffer when it is C-contiguous, else one contiguous copy. Keep the
    array alive for as long as the pointer is used."""
    array = np.asarray(image)
    if array.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8 RGB, got dtype {array.dtype}")
    if array.shape != (rows, cols, 3):
        raise ValueError(f"{name} must have shape ({rows}, {cols}, 3), got {array.shape}")
    array = np.ascontiguousarray(array)
    return array, array.ctypes.data_as(_native.c_uint8_p)


def float_input(tensor, shape, name):
    """(array, pointer) for a float32 tensor of `shape`, without a copy when it is C-contiguous."""
    array = np.asarray(tensor)
    if array.dtype != np.float32:
        raise ValueError(f"{name} must be float32, got dtype {array.dtype}")
    if array.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {array.shape}")
    array = np.ascontiguousarray(array)
    return array, array.ctypes.data_as(_native.c_float_p)


def output(out, shape, dtype, name):
    """(array, pointer) to write into: a new array, or `out` itself, which
    must then be writeable, C-contiguous, of `dtype` and `shape`, since a
    copy would not be seen by the caller."""
    if out is None:
        out = np.empty(shape, dtype)
    elif not isinstance(out, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(out).__name__}")
    elif out.dtype != dtype or out.shape != tuple(shape):
        raise ValueError(f"{name} must be {np.dtype(dtype)} of shape {tuple(shape)}, got {out.dtype} {out.shape}")
    elif not (out.flags.c_contiguous and out.flags.writeable):
        raise ValueError(f"{name} must be C-contiguous and writeable")
    pointer_type = _native.c_float_p if dtype == np.float32 else _native.c_uint8_p
    return out, out.ctypes.data_as(pointer_type)


def vector(value, length, name):
    """A ctypes double array from `length` numbers (any sequence or array)."""
    array = np.asarray(value, dtype=np.float64).ravel()
    if array.shape != (length,):
        raise ValueError(f"{name} must have {length} values, got {np.asarray(value).size}")
    return (ctypes.c_double * length)(*array)


def monotonic_stamp(value, name):
    """A time stamp in nanoseconds of the host's monotonic clock, checked:
    ctypes would turn -1 into 2**64 - 1 (a frame from the far future) and
    silently truncate a float."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int (nanoseconds, time.monotonic_ns()), got {type(value).__name__}")
    value = int(value)
    if not 0 <= value <= 2**63 - 1:
        raise ValueError(f"{name} = {value} is not a monotonic-clock stamp (0 to 2**63 - 1 ns)")
    return value
