#!/usr/bin/env python3
"""The perception pipeline as a Python user would write it, for speed comparison.

cv2 Farneback with the reference parameters, the zero-padded 25x25 block mean,
and the natural HHD in numpy (the Green's-function summation as one matrix
product with a matrix built once, the fastest way numpy offers for a 13x18
grid). One tick = both sensors, base -> current, SF and HHD tensors.

Run directly for timings (JSON with --json); `--check` verifies the output
against ../shared/reference/pipeline/expected.json so the comparison is
between two pipelines that compute the same thing.
"""

import argparse
import json
import pathlib
import statistics
import sys
import time

import cv2
import numpy as np

FARNEBACK = dict(pyr_scale=0.5, levels=3, winsize=45, iterations=3, poly_n=5, poly_sigma=1.2, flags=0)
BLOCK = 25


def block_mean(flow):
    """Zero-padded 25x25 block means of an (H, W, 2) flow -> (gh, gw, 2)."""
    h, w, _ = flow.shape
    gh, gw = -(-h // BLOCK), -(-w // BLOCK)
    padded = np.zeros((gh * BLOCK, gw * BLOCK, 2), np.float32)
    padded[:h, :w] = flow
    return padded.reshape(gh, BLOCK, gw, BLOCK, 2).mean(axis=(1, 3))


class NaturalHHD:
    """Natural HHD on a (ny, nx) grid with unit spacing, as pynhhd computes it."""

    def __init__(self, ny, nx, dy=1.0, dx=1.0):
        self.dy, self.dx = dy, dx
        y, x = np.indices((ny, nx), dtype=np.float64)
        py, px = (y * dy).ravel(), (x * dx).ravel()
        r = np.hypot(py[:, None] - py[None, :], px[:, None] - px[None, :])
        r[r == 0] = 0.5 * ((dy + dx) / 2.0)
        self.green = np.log(r) / (2.0 * np.pi) * (dy * dx)
        self.shape = (ny, nx)

    def decompose(self, field):
        u, v = field[..., 0].astype(np.float64), field[..., 1].astype(np.float64)
        dudy, dudx = np.gradient(u, self.dy, self.dx)
        dvdy, dvdx = np.gradient(v, self.dy, self.dx)
        sources = np.stack([(dudx + dvdy).ravel(), (dvdx - dudy).ravel()], axis=1)
        potentials = self.green @ sources
        d = potentials[:, 0].reshape(self.shape)
        r = potentials[:, 1].reshape(self.shape)
        ddy, ddx = np.gradient(d, self.dy, self.dx)
        rdy, rdx = np.gradient(r, self.dy, self.dx)
        irrotational = np.stack([ddx, ddy], axis=-1)
        solenoidal = np.stack([-rdy, rdx], axis=-1)
        return irrotational, solenoidal


def tick(hhd, pairs, timings):
    """One tick: both sensors. pairs = [(base_gray, current_gray)] * 2."""
    sf, out = [], []
    for base, current in pairs:
        t0 = time.perf_counter()
        flow = cv2.calcOpticalFlowFarneback(base, current, None, **FARNEBACK)
        t1 = time.perf_counter()
        grid = block_mean(flow)
        t2 = time.perf_counter()
        irr, sol = hhd.decompose(grid)
        t3 = time.perf_counter()
        timings["flow"].append(t1 - t0)
        timings["grid"].append(t2 - t1)
        timings["hhd"].append(t3 - t2)
        sf += [grid[..., 0], grid[..., 1]]
        out += [sol[..., 0], sol[..., 1], irr[..., 0], irr[..., 1]]
    return np.stack(sf).astype(np.float32), np.stack(out).astype(np.float32)


def load_gray(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        sys.exit(f"python_pipeline: cannot read {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def stats(samples):
    us = sorted(s * 1e6 for s in samples)
    p99 = us[min(len(us) - 1, int(round(0.99 * (len(us) - 1))))]
    return {"p50_us": statistics.median(us), "p99_us": p99, "n": len(us)}


def main():
    here = pathlib.Path(__file__).resolve().parent
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=pathlib.Path,
                        default=here.parent / "tests" / "fixtures" / "reference" / "pipeline")
    parser.add_argument("--ticks", type=int, default=60, help="timed ticks (after 5 warm-up ticks)")
    parser.add_argument("--threads", type=int, default=None,
                        help="cv2.setNumThreads (default: OpenCV's own choice, all cores)")
    parser.add_argument("--check", action="store_true", help="compare with expected.json and exit")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)

    expected = json.loads((args.reference / "expected.json").read_text())["cases"]
    cases = []
    for case in expected:
        name = case["name"]
        pairs = [(load_gray(args.reference / f"{name}_{side}_base.png"),
                  load_gray(args.reference / f"{name}_{side}_current.png")) for side in ("left", "right")]
        cases.append((case, pairs))
    hhd = NaturalHHD(*block_mean(np.zeros(cases[0][1][0][0].shape + (2,), np.float32)).shape[:2])

    if args.check:
        worst = 0.0
        for case, pairs in cases:
            sf, out = tick(hhd, pairs, {"flow": [], "grid": [], "hhd": []})
            worst = max(worst, float(np.abs(sf - np.array(case["shear_field"])).max()),
                        float(np.abs(out - np.array(case["hhd"])).max()))
        print(json.dumps({"max_abs_error": worst}))
        sys.exit(0 if worst < 1e-3 else 1)

    timings = {"flow": [], "grid": [], "hhd": [], "tick": []}
    for i in range(5 + args.ticks):
        _, pairs = cases[i % len(cases)]
        t0 = time.perf_counter()
        stage = {"flow": [], "grid": [], "hhd": []}
        tick(hhd, pairs, stage)
        elapsed = time.perf_counter() - t0
        if i >= 5:
            timings["tick"].append(elapsed)
            for k, v in stage.items():
                timings[k] += v
    report = {k: stats(v) for k, v in timings.items()}
    report["opencv"] = cv2.__version__
    report["threads"] = cv2.getNumThreads()
    if args.json:
        print(json.dumps(report))
    else:
        for k in ("flow", "grid", "hhd", "tick"):
            print(f"{k:5} p50 {report[k]['p50_us'] / 1e3:8.3f} ms  p99 {report[k]['p99_us'] / 1e3:8.3f} ms")


if __name__ == "__main__":
    main()
