#!/usr/bin/env python3
"""Checks what the installed wheel did (wheel/test.sh): the package, its
libtactile and ONNX Runtime came from the fresh venv, the shipped model
loaded with its own (fast) pipeline, and the example's numbers make sense:
no push gives (almost) no velocity, a push gives a velocity along it, and
the controller moves, then holds on a stale answer and commands a stop.

Usage: check_example.py WHERE.txt EXAMPLE.txt VENV
"""

import pathlib
import re
import sys

import numpy as np

# Nobody pushing: the model's rest bias was removed in training, and the
# synthetic frames differ from the base only by sensor noise (about 5 mm/s
# of answer, a twentieth of a 3 N push's).
REST_MAX_MPS = 0.01
# A 3 N push on the demonstration robot's admittance (B = 30 N s/m) is
# 0.1 m/s; the policy must move at least a fifth of that, mostly along it.
PUSH_MIN_MPS = 0.02
PUSH_MIN_COSINE = 0.8

VECTOR = r"\[([^\]]*)\]"


def vector(text):
    return np.array([float(v) for v in text.split()])


class CheckFailed(AssertionError):
    """A number or a path is not what it should be."""


def fail(message, text):
    raise CheckFailed(f"check_example: {message}\n--- output ---\n{text}")


def check_where(text, venv):
    lines = dict(line.split(" ", 1) for line in text.splitlines() if not line.startswith("mapped "))
    mapped = [line.split(" ", 1)[1] for line in text.splitlines() if line.startswith("mapped ")]
    site = str(pathlib.Path(venv).resolve())
    if not pathlib.Path(lines["package"]).resolve().is_relative_to(site):
        fail(f"tactile was imported from {lines['package']}, not from {site}", text)
    if not pathlib.Path(lines["models"]).resolve().is_relative_to(site):
        fail(f"the models came from {lines['models']}, not from the wheel", text)
    if lines["policy"] != "fast hhd":
        fail(f"the shipped model loaded as {lines['policy']!r}, expected its own 'fast hhd'", text)
    tactile = [p for p in mapped if "libtactile" in p]
    onnxruntime = [p for p in mapped if "libonnxruntime" in p]
    if not tactile or not all(pathlib.Path(p).is_relative_to(site) for p in tactile):
        fail(f"libtactile mapped from {tactile}, expected the wheel's copy in {site}", text)
    if not onnxruntime or not all(pathlib.Path(p).is_relative_to(site) for p in onnxruntime):
        fail(f"ONNX Runtime mapped from {onnxruntime}, expected the onnxruntime package's in {site}", text)
    print(f"check_example: package, libtactile ({tactile[0]}) and ONNX Runtime ({onnxruntime[0]}) from the venv")


def check_example(text):
    header = re.search(r"^libtactile \S+, model hhd-sfe-pt\.onnx \(hhd, fast preprocessing\), input \(8, 13, 18\)$",
                       text, re.M)
    if not header:
        fail("no header naming the shipped model with its fast HHD pipeline", text)
    pushes = [(vector(p), vector(v)) for p, v in
              re.findall(rf"^push {VECTOR} N: .* tool-frame velocity {VECTOR} m/s$", text, re.M)]
    if len(pushes) < 2:
        fail(f"expected a line per push (at least none and one), got {len(pushes)}", text)
    for push, velocity in pushes:
        speed = np.linalg.norm(velocity)
        if not push.any():
            if speed > REST_MAX_MPS:
                fail(f"no push, yet a speed of {speed:.4f} m/s (at most {REST_MAX_MPS})", text)
            continue
        along = velocity @ push / np.linalg.norm(push)
        cosine = along / max(speed, 1e-12)
        if along < PUSH_MIN_MPS or cosine < PUSH_MIN_COSINE:
            fail(f"push {push} N gives {velocity} m/s: {along:.4f} m/s along it (at least {PUSH_MIN_MPS}), "
                 f"cosine {cosine:.2f} (at least {PUSH_MIN_COSINE})", text)
    if not re.search(r"^controller at 100 Hz: perception valid=True", text, re.M):
        fail("the controller's perception was not valid", text)
    ticks = re.findall(rf"^tick +(\d+): (\w+) +velocity {VECTOR} m/s hold=(\w+)$", text, re.M)
    moving = [vector(v) for _, kind, v, hold in ticks if kind == "delta_pose" and hold == "none"]
    if not moving or not np.linalg.norm(moving[-1]) > 0:
        fail("the controller never moved on the fresh answer", text)
    speeds = [np.linalg.norm(v) for v in moving]
    if any(b < a - 1e-9 for a, b in zip(speeds, speeds[1:])):
        fail(f"the speed should ramp up while the answer is fresh, got {speeds}", text)
    holds = [hold for *_, hold in ticks]
    if "stale" not in holds or ticks[-1][1] != "stop" or "the controller commanded a stop" not in text:
        fail("without new frames the controller must hold (stale) and then command a stop", text)
    if np.linalg.norm(vector(ticks[-1][2])) != 0:
        fail("the stop must come with zero velocity", text)
    rest = next(v for p, v in pushes if not p.any())
    print(f"check_example: rest {np.linalg.norm(rest):.4f} m/s, "
          + ", ".join(f"push {p} N -> {v} m/s" for p, v in pushes if p.any())
          + f"; {len(moving)} ticks moving, then stale and a stop")


def main():
    where, example, venv = sys.argv[1:]
    try:
        check_where(pathlib.Path(where).read_text(), venv)
        check_example(pathlib.Path(example).read_text())
    except CheckFailed as e:
        sys.exit(str(e))


if __name__ == "__main__":
    main()
