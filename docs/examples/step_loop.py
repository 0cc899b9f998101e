#!/usr/bin/env python3
"""The step-form controller from Python, with a perception thread and a
command loop, as the user guide shows it. Synthetic GelSlims and a robot
that goes exactly where it is told stand in for your cameras and robot.

Usage: step_loop.py MODEL.onnx [SECONDS]
"""

import sys
import threading
import time

import numpy as np

import tactile


def main():
    model = sys.argv[1]
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    left_gel, right_gel = tactile.Synthetic("left", seed=1), tactile.Synthetic("right", seed=2)

    # ANCHOR: setup
    # The pipeline the model declares (the shipped hhd-sfe-pt.onnx: fast, HHD).
    policy = tactile.Policy.load(model)
    robot = tactile.robot_profile("panda")        # a dict: adapt it to your robot
    controller = tactile.Controller(policy, robot=robot, shaping={"max_speed": 0.1})
    # ANCHOR_END: setup

    # ANCHOR: loop
    controller.tare(left_gel.read()[0], right_gel.read()[0])   # grasped, nobody touching
    for gel in (left_gel, right_gel):
        gel.set_load(shear_u=3.0, shear_v=0.0, normal=20.0, torsion=0.0)

    cameras_on = threading.Event()
    cameras_on.set()

    def perceive():                                # the perception thread, 30 Hz
        next_t = time.monotonic()
        while cameras_on.is_set():
            next_t += 1 / 30
            time.sleep(max(0.0, next_t - time.monotonic()))
            capture_ns = time.monotonic_ns()       # CLOCK_MONOTONIC, like the controller's clock
            valid, _ = controller.feed(left_gel.read()[0], right_gel.read()[0], capture_ns)
            if not valid:
                print("no answer:", controller.last_perception_error, file=sys.stderr)

    perception = threading.Thread(target=perceive)
    perception.start()
    position = np.array([0.45, 0.0, 0.35])        # the stand-in robot
    period = 1 / controller.rate_hz
    start = time.monotonic()
    try:
        for tick in range(1, 100_000):
            time.sleep(max(0.0, start + tick * period - time.monotonic()))
            command = controller.step(position, np.zeros(3), time.monotonic_ns())
            if command.kind == "delta_pose":
                position = position + command.value
            elif command.kind == "velocity":
                position = position + command.value * period
            if tick % 25 == 0 or command.kind == "stop":
                print(f"t {tick * period:.2f} s: {command.kind:<10} hold={command.hold:<7} "
                      f"v {np.round(command.velocity, 4) + 0.0} m/s")
            if tick * period >= seconds:
                cameras_on.clear()                 # the cameras stop: the answers go stale
            if not cameras_on.is_set() and command.kind == "stop":
                break                              # (the first tick, before any answer, is a stop too)
    finally:
        cameras_on.clear()
        perception.join()
        controller.close()                         # frees the policy too
    # ANCHOR_END: loop


if __name__ == "__main__":
    main()
