"""Perception: the two-sensor pipeline (images in, policy tensors out) and
the sensors that deliver images (a synthetic GelSlim, a camera)."""

import ctypes
import os
from typing import NamedTuple

import numpy as np

from . import _native
from ._common import Owned, choice, image_pointer, output
from .errors import check


def pipeline_options(mode=None, representation=None, rows=320, cols=427, tac_rows=80, tac_cols=107,
                     parallel=True):
    """A tactile_pipeline_options: the library's defaults, then these
    fields. A mode or representation of None stays the library's default,
    "as the model declares" (compat / HHD where there is no model)."""
    options = _native.PipelineOptions()
    check(_native.lib().tactile_pipeline_options_default(ctypes.byref(options)))
    if mode is not None:
        options.mode = choice("mode", mode, _native.MODES)
    if representation is not None:
        options.representation = choice("representation", representation, _native.REPRESENTATIONS)
    options.image_rows, options.image_cols = rows, cols
    options.tac_rows, options.tac_cols = tac_rows, tac_cols
    options.parallel = int(bool(parallel))
    return options


class Pipeline(Owned):
    """Two GelSlim images (left, right) against their base images, to the
    tensor a policy takes: HHD [8, 13, 18], SF [4, 13, 18] or TAC
    [6, tac_rows, tac_cols]. On its own it defaults to compat and HHD;
    Pipeline.for_policy(policy) makes the one a loaded policy takes. One call at a time (calls from several
    threads are serialised); use one Pipeline per thread for parallelism.
    """

    _free_function = "tactile_pipeline_free"

    @classmethod
    def for_policy(cls, policy, rows=320, cols=427, parallel=True):
        """The pipeline a Policy takes: its preprocessing and representation
        (and a TAC model's grid), for images of rows x cols."""
        tac_rows, tac_cols = policy.input_shape[1:] if policy.representation == "tac" else (80, 107)
        return cls(policy.mode, policy.representation, rows, cols, tac_rows, tac_cols, parallel)

    def __init__(self, mode="compat", representation="hhd", rows=320, cols=427, tac_rows=80, tac_cols=107,
                 parallel=True):
        options = pipeline_options(mode, representation, rows, cols, tac_rows, tac_cols, parallel)
        handle = _native.pipeline_p()
        check(_native.lib().tactile_pipeline_new(ctypes.byref(options), ctypes.byref(handle)))
        super().__init__(handle)
        self.mode, self.representation = mode, representation
        self.image_shape = (rows, cols, 3)
        shape = (ctypes.c_uint32 * 3)()
        with self._lock:
            check(_native.lib().tactile_pipeline_tensor_shape(self._live(), shape))
        self.tensor_shape = tuple(shape)

    def set_base(self, side, image):
        """Sets (or replaces: re-tare) the undeformed image of `side` ("left" or "right")."""
        side_id = choice("side", side, _native.SIDES)
        image, pointer = image_pointer(image, *self.image_shape[:2], "image")
        with self._lock:
            check(_native.lib().tactile_pipeline_set_base(self._live(), side_id, pointer, image.nbytes))

    def process(self, left, right, out=None):
        """The tensor for one synchronised pair, float32 of `tensor_shape`,
        written into `out` when given (no allocation, no copy)."""
        left, left_p = image_pointer(left, *self.image_shape[:2], "left")
        right, right_p = image_pointer(right, *self.image_shape[:2], "right")
        out, out_p = output(out, self.tensor_shape, np.float32, "out")
        with self._lock:
            check(_native.lib().tactile_pipeline_process(self._live(), left_p, right_p, left.nbytes, out_p, out.size))
        return out

    def shear_field(self, out=None):
        """The last pair's shear field, float32 [4, 13, 18] (HHD and SF pipelines)."""
        if self.representation == "tac":
            raise ValueError("a TAC pipeline computes no shear field")
        out, out_p = output(out, (4,) + self.tensor_shape[1:], np.float32, "out")
        with self._lock:
            check(_native.lib().tactile_pipeline_shear_field(self._live(), out_p, out.size))
        return out


class FrameInfo(NamedTuple):
    """The stamps of a frame: sequence number, capture and receive time (ns)."""

    seq: int
    capture_ns: int
    receive_ns: int


class _Sensor(Owned):
    """A sensor that renders or captures rows x cols RGB frames."""

    _read_function = ""

    def __init__(self, handle, rows, cols):
        super().__init__(handle)
        self.image_shape = (rows, cols, 3)

    def read(self, out=None):
        """(image, FrameInfo): the next frame as HxWx3 uint8 RGB, written into `out` when given."""
        out, out_p = output(out, self.image_shape, np.uint8, "out")
        info = _native.FrameInfo()
        with self._lock:
            check(getattr(_native.lib(), self._read_function)(self._live(), out_p, out.nbytes, ctypes.byref(info)))
        return out, FrameInfo(info.seq, info.capture_ns, info.receive_ns)


class Synthetic(_Sensor):
    """A synthetic GelSlim: deterministic frames of a commanded contact load,
    stamped in virtual time (30 Hz from 0), for tests without hardware."""

    _free_function = "tactile_synthetic_free"
    _read_function = "tactile_synthetic_read"

    def __init__(self, side="left", seed=1, rows=320, cols=427):
        handle = _native.synthetic_p()
        check(_native.lib().tactile_synthetic_new(choice("side", side, _native.SIDES), seed, rows, cols,
                                                  ctypes.byref(handle)))
        super().__init__(handle, rows, cols)

    def set_load(self, shear_u=0.0, shear_v=0.0, normal=0.0, torsion=0.0):
        """The load the next frames show, gel frame: shear along image u
        (columns) and v (rows) and normal force in N, torsion in N m."""
        with self._lock:
            check(_native.lib().tactile_synthetic_set_load(self._live(), shear_u, shear_v, normal, torsion))


class Camera(_Sensor):
    """A camera through OpenCV: a device node or video file (`path`), or
    /dev/video<index>; frames are resized to rows x cols if needed."""

    _free_function = "tactile_camera_free"
    _read_function = "tactile_camera_read"

    def __init__(self, path=None, index=0, side="left", rows=320, cols=427):
        handle = _native.camera_p()
        encoded = None if path is None else os.fsencode(path)
        check(_native.lib().tactile_camera_open(encoded, index, choice("side", side, _native.SIDES), rows, cols,
                                                ctypes.byref(handle)))
        super().__init__(handle, rows, cols)
