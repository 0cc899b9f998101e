#!/usr/bin/env python3
"""libtactile from Python: the shipped policy on synthetic GelSlim frames,
then the controller in step form, as a host with its own robot loop would
use it.

Usage: pipeline_and_controller.py [--model MODEL.onnx] [--push FX,FY,FZ]

The model defaults to the shipped policy (tactile.models_dir(): bundled in
the wheel, or models/ of a checkout), which was trained for the fast
preprocessing; the pipeline and the controller take its own settings. The
frames come from the library's synthetic GelSlim, so nothing but the
`tactile` package (and its numpy and onnxruntime) is needed: after
`pip install tactile-*.whl` this runs with no environment variables.

Output: for each push (tool frame, N), the policy's tool-frame velocity
(m/s); then the controller's commands after one fresh frame, until the
answer goes stale and it commands a stop.
"""

import argparse
import pathlib

import numpy as np

import tactile

GRIP_N = 15.0  # each finger's normal force when nothing else acts (the reference grasp)


def gel_loads(push, grip=GRIP_N):
    """What each gel feels, in its own frame (shear u, shear v, normal), when
    the grasped object is pushed with `push` (tool frame, N) on the
    reference gripper: tool x along the left gel's u and against the
    right's, tool z along both gels' v, tool y (right finger to left)
    presses the left gel and relieves the right one; the push is shared by
    the two fingers."""
    fx, fy, fz = push
    left = (fx / 2, fz / 2, max(grip + fy / 2, 0.0))
    right = (-fx / 2, fz / 2, max(grip - fy / 2, 0.0))
    return left, right


class Gripper:
    """The two synthetic GelSlims of the reference gripper."""

    def __init__(self):
        self.sensors = (tactile.Synthetic("left", seed=1), tactile.Synthetic("right", seed=2))

    def frames(self, push):
        """A synchronised pair (left, right) of HxWx3 uint8 RGB frames under `push`."""
        images = []
        for sensor, (u, v, normal) in zip(self.sensors, gel_loads(push)):
            sensor.set_load(shear_u=u, shear_v=v, normal=normal)
            images.append(sensor.read()[0])
        return images

    def close(self):
        for sensor in self.sensors:
            sensor.close()


def show(vector):
    """A vector at 0.1 mm/s resolution, without negative zeros."""
    return np.array2string(np.round(vector, 4) + 0.0)


def parse_push(text):
    values = [float(v) for v in text.split(",")]
    if len(values) != 3:
        raise argparse.ArgumentTypeError("a push is FX,FY,FZ (newtons, tool frame)")
    return tuple(values)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=pathlib.Path, default=None,
                        help="an ONNX policy (default: the shipped hhd-sfe-pt.onnx)")
    parser.add_argument("--push", type=parse_push, action="append",
                        help="a push to try, FX,FY,FZ in N (repeatable; default: none, +x, +z)")
    args = parser.parse_args()
    model = args.model or tactile.models_dir() / "hhd-sfe-pt.onnx"
    pushes = args.push or [(0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, 0.0, 3.0)]

    # The policy, with the pipeline its model declares (no mode given).
    policy = tactile.Policy.load(model)
    print(f"libtactile {tactile.version()}, model {model.name} "
          f"({policy.representation}, {policy.mode} preprocessing), input {policy.input_shape}")

    # Perception: base images once (tare: the grasp, nobody pushing), then one tensor per pair.
    gripper = Gripper()
    base = gripper.frames((0.0, 0.0, 0.0))
    with tactile.Pipeline.for_policy(policy) as pipeline:
        pipeline.set_base("left", base[0])
        pipeline.set_base("right", base[1])
        for push in pushes:
            tensor = pipeline.process(*gripper.frames(push))
            velocity = policy.infer(tensor)
            print(f"push {show(np.array(push))} N: tensor max |value| {np.abs(tensor).max():.4f}, "
                  f"tool-frame velocity {show(velocity)} m/s")

    # The controller takes the policy over; one fresh frame of the last push, then none.
    with tactile.Controller(policy, robot="panda") as controller:
        period_ns = int(1e9 / controller.rate_hz)
        now_ns = 1_000_000_000
        position = np.array([0.45, 0.0, 0.35])
        controller.tare(*base)
        valid, answer = controller.feed(*gripper.frames(pushes[-1]), now_ns)
        print(f"controller at {controller.rate_hz:g} Hz: perception valid={valid}, "
              f"tool-frame velocity {show(answer)} m/s")
        for tick in range(12):
            command = controller.step(position, np.zeros(3), now_ns + tick * period_ns)
            if command.kind == "delta_pose":
                position = command.position
            print(f"tick {tick:2d}: {command.kind:<10} velocity {show(command.velocity)} m/s "
                  f"hold={command.hold}")
            if command.kind == "stop":
                print("stale sensor: the controller commanded a stop")
                break
    gripper.close()


if __name__ == "__main__":
    main()
