"""Recording frames and robot state to MCAP (ROS 2 messages) from Python,
and replaying recordings: the same files `tactile record` writes and
Foxglove, `ros2 bag` and the `mcap` packages read."""

import ctypes
import os

import numpy as np

from . import _native
from ._common import Owned, choice, image_pointer, output
from .errors import SensorError, check
from .perception import FrameInfo


def _doubles(values, n, name):
    if values is None:
        return None
    array = (ctypes.c_double * n)(*map(float, values))
    if len(values) != n:
        raise ValueError(f"{name} needs {n} numbers, got {len(values)}")
    return array


class Recorder(Owned):
    """Writes a recording; close() (or leaving `with`) finishes the file."""

    _free_function = "tactile_recorder_close"

    def __init__(self, path):
        handle = _native.recorder_p()
        check(_native.lib().tactile_recorder_open(os.fsencode(path), ctypes.byref(handle)))
        super().__init__(handle)

    def write_frame(self, side, image, capture_ns, receive_ns=None, base=False):
        """Records one HxWx3 uint8 RGB frame of `side` ("left"/"right");
        `base=True` records it as the side's base (tare) image."""
        if not isinstance(image, np.ndarray) or image.ndim != 3:
            raise ValueError("image must be an HxWx3 uint8 array")
        image, pointer = image_pointer(image, image.shape[0], image.shape[1], "image")
        with self._lock:
            check(_native.lib().tactile_recorder_write_frame(
                self._live(), choice("side", side, _native.SIDES), pointer, image.nbytes, image.shape[0],
                image.shape[1], capture_ns, capture_ns if receive_ns is None else receive_ns, int(base)))

    def write_state(self, t_ns, twist=None, position=None, orientation=None, force=None):
        """Records robot state at `t_ns`: twist (tool frame, m/s), position
        (base frame, m) with orientation (x, y, z, w), finger force (tool
        frame, N); leave any out."""
        arrays = [_doubles(twist, 3, "twist"), _doubles(position, 3, "position"),
                  _doubles(orientation, 4, "orientation"), _doubles(force, 3, "force")]
        with self._lock:
            check(_native.lib().tactile_recorder_write_state(self._live(), t_ns, *arrays))

    def close(self):
        """Finishes the file (summary and index); calling it again does nothing."""
        with self._lock:
            handle, self._handle = self._handle, None
            if handle is not None:
                check(_native.lib().tactile_recorder_close(handle))


class Replay(Owned):
    """Replays a recording pair by pair: `speed` 1 is real time, N is N
    times faster, 0 as fast as possible. Iterating yields (left, right,
    left_info, right_info) until the end."""

    _free_function = "tactile_replay_free"

    def __init__(self, path, speed=0.0):
        handle = _native.replay_p()
        check(_native.lib().tactile_replay_open(os.fsencode(path), float(speed), ctypes.byref(handle)))
        super().__init__(handle)
        rows, cols, pairs, truncated = ctypes.c_uint32(), ctypes.c_uint32(), ctypes.c_uint64(), ctypes.c_uint32()
        check(_native.lib().tactile_replay_info(handle, ctypes.byref(rows), ctypes.byref(cols), ctypes.byref(pairs),
                                                ctypes.byref(truncated)))
        self.image_shape = (rows.value, cols.value, 3)
        self.pairs = pairs.value
        self.truncated = bool(truncated.value)

    def base(self, side):
        """A side's base image (its recorded base, or its first frame)."""
        out, pointer = output(None, self.image_shape, np.uint8, "out")
        with self._lock:
            check(_native.lib().tactile_replay_base(self._live(), choice("side", side, _native.SIDES), pointer,
                                                    out.nbytes))
        return out

    def read(self):
        """The next pair, or None at the end of the recording."""
        left, lp = output(None, self.image_shape, np.uint8, "left")
        right, rp = output(None, self.image_shape, np.uint8, "right")
        li, ri = _native.FrameInfo(), _native.FrameInfo()
        with self._lock:
            try:
                check(_native.lib().tactile_replay_read(self._live(), lp, rp, left.nbytes, ctypes.byref(li),
                                                        ctypes.byref(ri)))
            except SensorError as e:
                if "end of recording" in str(e):
                    return None
                raise
        return (left, right, FrameInfo(li.seq, li.capture_ns, li.receive_ns),
                FrameInfo(ri.seq, ri.capture_ns, ri.receive_ns))

    def __iter__(self):
        while (pair := self.read()) is not None:
            yield pair
