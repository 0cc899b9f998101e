#!/usr/bin/env python3
"""Fixtures for the C, C++ and Python tests of libtactile.

From the bundled reference pairs: raw RGB images (what a C host has in
memory), the lab's reference tensors of expected.json (OpenCV + pynhhd: the
goldens the bindings are checked against), and the tensors the Rust API
computes (through `tactile shear`: for checks of ABI equivalence with the
Rust API only), all as raw little-endian float32; plus a contract-conforming
linear policy model written by `tactile policy example` and its answer on
pair00's reference HHD tensor from ONNX's own pure-Python reference
evaluator, not from libtactile's ONNX Runtime. Usage:
make_fixtures.py TACTILE_BINARY OUTDIR
"""

import json
import pathlib
import subprocess
import sys

import cv2
import numpy as np
import onnx
from onnx.reference import ReferenceEvaluator

HERE = pathlib.Path(__file__).resolve().parent
PAIRS = HERE.parent / "fixtures" / "reference" / "pipeline"


def main():
    tactile, out = sys.argv[1], pathlib.Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    expected = json.loads((PAIRS / "expected.json").read_text())["cases"]
    names = []
    for case in expected:
        name = case["name"]
        names.append(name)
        paths = {}
        for side in ("left", "right"):
            for which in ("base", "current"):
                png = PAIRS / f"{name}_{side}_{which}.png"
                rgb = cv2.cvtColor(cv2.imread(str(png), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
                (out / f"{name}_{side}_{which}.rgb").write_bytes(np.ascontiguousarray(rgb).tobytes())
                paths[f"{side}_{which}"] = str(png)
        np.asarray(case["hhd"], np.float32).tofile(out / f"{name}_expected_hhd.f32")
        np.asarray(case["shear_field"], np.float32).tofile(out / f"{name}_expected_sf.f32")
        rust = json.loads(subprocess.run(
            [tactile, "shear", "--left-base", paths["left_base"], "--left", paths["left_current"],
             "--right-base", paths["right_base"], "--right", paths["right_current"]],
            check=True, capture_output=True, text=True).stdout)
        np.asarray(rust["hhd"], np.float32).tofile(out / f"{name}_rust_hhd.f32")
        np.asarray(rust["shear_field"], np.float32).tofile(out / f"{name}_rust_sf.f32")
    model = out / "linear_hhd.onnx"
    subprocess.run([tactile, "policy", "example", str(model), "--kind", "linear",
                    "--representation", "hhd", "--seed", "5"], check=True, capture_output=True)
    (out / "reference_velocity.f32").write_bytes(reference_velocity(model, out / f"{names[0]}_expected_hhd.f32"))
    (out / "pairs.txt").write_text("\n".join(names) + "\n")


def reference_velocity(model_path, tensor_path):
    """The model's answer on one [C][H][W] float32 tensor, from the ONNX
    reference evaluator: the input's name and shape are read from the model
    (one input of [batch, C, H, W]), the tensor goes in as a batch of one."""
    model = onnx.load(str(model_path))
    (graph_input,) = model.graph.input
    (graph_output,) = model.graph.output
    dims = [d.dim_value if d.HasField("dim_value") else None for d in graph_input.type.tensor_type.shape.dim]
    if len(dims) != 4 or dims[0] is not None or None in dims[1:]:
        sys.exit(f"{model_path}: input {graph_input.name} has shape {dims}, not [batch, C, H, W]")
    tensor = np.fromfile(tensor_path, np.float32).reshape(1, *dims[1:])
    (velocity,) = ReferenceEvaluator(model).run([graph_output.name], {graph_input.name: tensor})
    if velocity.shape != (1, 3) or velocity.dtype != np.float32:
        sys.exit(f"{model_path}: {graph_output.name} is {velocity.dtype} {velocity.shape}, not float32 (1, 3)")
    return velocity[0].tobytes()


if __name__ == "__main__":
    main()
