#!/usr/bin/env python3
"""Fixtures for the C, C++ and Python tests of libtactile.

From the bundled reference pairs: raw RGB images (what a C host has in
memory), the reference tensors of expected.json, and the tensors the Rust
API computes (through `tactile shear`), all as raw little-endian float32;
plus a contract-conforming linear policy model written by `tactile policy
example`. Usage: make_fixtures.py TACTILE_BINARY OUTDIR
"""

import json
import pathlib
import subprocess
import sys

import cv2
import numpy as np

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
    # What the Rust policy answers for the first pair's HHD tensor.
    hhd = np.fromfile(out / f"{names[0]}_rust_hhd.f32", np.float32).reshape(8, 13, 18)
    tensor_json = out / "tensor.json"
    tensor_json.write_text(json.dumps({"tactile": hhd.tolist()}))
    answer = json.loads(subprocess.run([tactile, "policy", "run", str(model), "--input", str(tensor_json)],
                                       check=True, capture_output=True, text=True).stdout)
    np.asarray(answer["velocity"], np.float32).tofile(out / "rust_velocity.f32")
    (out / "pairs.txt").write_text("\n".join(names) + "\n")


if __name__ == "__main__":
    main()
