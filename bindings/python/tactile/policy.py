"""The learned policy: an ONNX model that turns the pipeline's tensor into a
tool-frame velocity, checked against the model contract when loaded."""

import ctypes
import os

import numpy as np

from . import _native
from ._common import Owned, float_input
from .errors import check
from .perception import pipeline_options


class Policy(Owned):
    """A loaded ONNX policy. Make one with Policy.load; hand it to a
    Controller (which then owns it) or use infer() directly."""

    _free_function = "tactile_policy_free"

    def __init__(self, handle, pipeline):
        super().__init__(handle)
        self.pipeline = pipeline  # the tactile_pipeline_options it was checked against
        shape = (ctypes.c_uint32 * 3)()
        with self._lock:
            check(_native.lib().tactile_policy_input_shape(self._live(), shape))
        self.input_shape = tuple(shape)
        # The pipeline it runs with ("fast"/"compat", "hhd"/"sf"/"tac"), as its contract says.
        self.mode = self.metadata("tactile.preprocessing")
        self.representation = self.metadata("tactile.representation")

    @classmethod
    def load(cls, path, mode=None, representation=None, rows=320, cols=427, tac_rows=80, tac_cols=107,
             intra_threads=1, onnxruntime=None):
        """Loads the model at `path` and checks it against the contract.
        `mode` ("compat", "fast") and `representation` ("hhd", "sf", "tac")
        default to what the model declares; given, they must be what it
        was trained for (else ModelError, naming the field). `onnxruntime`:
        the ONNX Runtime library's path; by default $ORT_DYLIB_PATH, else
        the one inside the installed `onnxruntime` package, else the
        library's own search (a checkout's .deps/)."""
        pipeline = pipeline_options(mode, representation, rows, cols, tac_rows, tac_cols)
        options = _native.PolicyOptions()
        check(_native.lib().tactile_policy_options_default(ctypes.byref(options)))
        options.intra_threads = intra_threads
        if onnxruntime is None:
            onnxruntime = _native.onnxruntime_library()
        if onnxruntime is not None:
            options.library_path = os.fsencode(onnxruntime)
        handle = _native.policy_p()
        check(_native.lib().tactile_policy_load(os.fsencode(path), ctypes.byref(pipeline), ctypes.byref(options),
                                                ctypes.byref(handle)))
        return cls(handle, pipeline)

    def metadata(self, key):
        """A contract property: "tactile.representation", "tactile.grid",
        "tactile.preprocessing", "tactile.velocity_frame",
        "tactile.velocity_units" or "tactile.model_card"."""
        value = ctypes.c_char_p()
        with self._lock:
            check(_native.lib().tactile_policy_metadata(self._live(), key.encode(), ctypes.byref(value)))
            return value.value.decode()

    def infer(self, tensor):
        """The tool-frame velocity (m/s, float32 [3]) for a float32 tensor of
        `input_shape`; NonFiniteError if the model answers NaN."""
        tensor, tensor_p = float_input(tensor, self.input_shape, "tensor")
        velocity = np.empty(3, np.float32)
        with self._lock:
            check(_native.lib().tactile_policy_infer(self._live(), tensor_p, tensor.size,
                                                     velocity.ctypes.data_as(_native.c_float_p)))
        return velocity

    def _hand_over(self):
        """The handle, now owned by a Controller: this object is closed but
        must not free it."""
        return self._release("this Policy was handed to a Controller, which owns it now")
