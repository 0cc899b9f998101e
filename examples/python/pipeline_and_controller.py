#!/usr/bin/env python3
"""libtactile from Python: the pipeline on a bundled reference pair, then the
controller in step form, as a host with its own robot loop would use it.

Usage: pipeline_and_controller.py [--pair pair00] [--model MODEL.onnx]

The model defaults to the linear policy the C fixtures include
(out/c-fixtures/linear_hhd.onnx; make one with `tactile policy example`).
The library is found as the `tactile` package documents ($TACTILE_LIBRARY).
"""

import argparse
import pathlib
import sys

import cv2
import numpy as np

import tactile

REPO = pathlib.Path(__file__).resolve().parents[2]
PAIRS = REPO / "tests" / "fixtures" / "reference" / "pipeline"


def read_rgb(path):
    """An HxWx3 uint8 RGB image (OpenCV reads BGR)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        sys.exit(f"cannot read {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def show(vector):
    """A vector at 0.1 mm/s resolution, without negative zeros."""
    return np.array2string(np.round(vector, 4) + 0.0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", default="pair00")
    parser.add_argument("--model", type=pathlib.Path, default=REPO / "out" / "c-fixtures" / "linear_hhd.onnx")
    args = parser.parse_args()
    if not args.model.is_file():
        sys.exit(f"no model at {args.model}: make one with `tactile policy example {args.model}`")
    images = {(side, which): read_rgb(PAIRS / f"{args.pair}_{side}_{which}.png")
              for side in ("left", "right") for which in ("base", "current")}
    print(f"libtactile {tactile.version()}, pair {args.pair}")

    # Perception: base images once (tare), then one tensor per pair of frames.
    with tactile.Pipeline(mode="compat", representation="hhd") as pipeline:
        pipeline.set_base("left", images["left", "base"])
        pipeline.set_base("right", images["right", "base"])
        tensor = pipeline.process(images["left", "current"], images["right", "current"])
        field = pipeline.shear_field()
    print(f"HHD tensor {tensor.shape}: max |value| {np.abs(tensor).max():.4f}; "
          f"shear field {field.shape}: max |shear| {np.abs(field).max():.4f} px")

    # The policy on that tensor, then handed to a controller (which owns it).
    policy = tactile.Policy.load(args.model)
    velocity = policy.infer(tensor)
    print(f"policy ({policy.metadata('tactile.representation')}, "
          f"{policy.metadata('tactile.preprocessing')}): tool-frame velocity {show(velocity)} m/s")

    with tactile.Controller(policy, robot="panda") as controller:
        period_ns = int(1e9 / controller.rate_hz)
        now_ns = 1_000_000_000
        position = np.array([0.45, 0.0, 0.35])
        controller.tare(images["left", "base"], images["right", "base"])
        valid, answer = controller.feed(images["left", "current"], images["right", "current"], now_ns)
        print(f"controller at {controller.rate_hz:g} Hz: perception valid={valid}, velocity {show(answer)}")
        # One fresh frame, then none: the answer goes stale and the command ramps to a stop.
        for tick in range(12):
            command = controller.step(position, np.zeros(3), now_ns + tick * period_ns)
            if command.kind == "delta_pose":
                position = command.position
            print(f"tick {tick:2d}: {command.kind:<10} velocity {show(command.velocity)} "
                  f"hold={command.hold}")
            if command.kind == "stop":
                print("stale sensor: the controller commanded a stop")
                break


if __name__ == "__main__":
    main()
