"""`tactile metrics` against independent implementations: frechetdist
(PyPI) for the discrete Fréchet distance, numpy for the rest, on random
and adversarial paths. TACTILE_BIN is the tactile binary."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from frechetdist import frdist

ROOT = pathlib.Path(__file__).resolve().parents[2]
TACTILE = os.environ.get("TACTILE_BIN", str(ROOT / "target" / "debug" / "tactile"))
WORKSPACE = {"min": [0.0, -0.3, 0.1], "max": [0.5, 0.3, 0.5]}
LONGEST = 0.6
sys.setrecursionlimit(100000)  # frechetdist recurses once per sample pair step


def run_metrics(tmp_path, t, path, start, goal, force):
    traj = {"t": list(map(float, t)), "path": np.asarray(path).tolist(), "start": list(start),
            "goal": list(goal), "workspace": WORKSPACE, "force": np.asarray(force).tolist()}
    file = tmp_path / "traj.json"
    file.write_text(json.dumps(traj))
    out = subprocess.run([TACTILE, "metrics", str(file)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def reference(t, path, start, goal, force):
    """The six metrics as docs/src/qualifying.md and the paper define them, here."""
    path, start, goal = np.asarray(path, float), np.asarray(start, float), np.asarray(goal, float)
    n = len(path)
    line = start + np.linspace(0.0, 1.0, max(n, 2))[:, None] * (goal - start)
    tol = 0.15 * LONGEST
    success = np.linalg.norm(path[-1] - goal) <= tol
    axis = goal - start
    straight = np.linalg.norm(axis)
    s = np.clip((path - start) @ axis / straight**2, 0, 1) if straight > 0 else np.zeros(n)
    rmse = np.sqrt(np.mean(np.sum((path - (start + s[:, None] * axis)) ** 2, axis=1)))
    length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
    inside = np.linalg.norm(path - goal, axis=1) <= tol
    k = n
    while k > 0 and inside[k - 1]:
        k -= 1
    return {
        "frechet_m": frdist(path, line),
        "rmse_m": rmse if success else None,
        "path_inefficiency": (length / straight) if success and straight > 0 else None,
        "resistive_force_n": float(np.mean(np.linalg.norm(np.asarray(force, float), axis=1))),
        "duration_s": (t[k] - t[0]) if success and k < n else None,
        "success": bool(success),
    }


def assert_same(got, want):
    for key, value in want.items():
        if value is None or isinstance(value, bool):
            assert got[key] == value, (key, got[key], value)
        else:
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (key, got[key], value)


def random_walk(rng, n, start, goal, wander):
    s = np.linspace(0, 1, n)[:, None]
    return np.asarray(start) + s * (np.asarray(goal) - np.asarray(start)) + rng.normal(0, wander, (n, 3)).cumsum(0) * 0.1


@pytest.mark.parametrize("seed", range(12))
def test_random_paths(tmp_path, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 300))
    start, goal = rng.uniform([0, -0.3, 0.1], [0.5, 0.3, 0.5], (2, 3))
    path = random_walk(rng, n, start, goal, float(rng.uniform(0.001, 0.05)))
    t = np.cumsum(rng.uniform(0.001, 0.05, n))
    force = rng.normal(0, 3, (n, 3))
    assert_same(run_metrics(tmp_path, t, path, start, goal, force), reference(t, path, start, goal, force))


ADVERSARIAL = {
    # Back and forth along the line: Fréchet sees the reversal, RMSE does not.
    "back_and_forth": lambda: np.concatenate([np.linspace(0, 1, 40), np.linspace(1, 0.3, 30), np.linspace(0.3, 1, 30)]),
    # Standing still at the start, then one jump to the goal.
    "stall_then_jump": lambda: np.concatenate([np.zeros(99), [1.0]]),
    # Past the goal and back.
    "overshoot": lambda: np.concatenate([np.linspace(0, 1.4, 60), np.linspace(1.4, 1.0, 20)]),
    # Every sample twice.
    "duplicates": lambda: np.repeat(np.linspace(0, 1, 25), 2),
}


@pytest.mark.parametrize("name", sorted(ADVERSARIAL))
def test_adversarial_paths(tmp_path, name):
    start, goal = np.array([0.1, -0.2, 0.2]), np.array([0.4, 0.2, 0.3])
    s = ADVERSARIAL[name]()
    path = start + s[:, None] * (goal - start)
    path[:, 2] += 0.01 * np.sin(np.arange(len(s)))  # off the line a little
    t = np.arange(len(s)) * 0.02
    force = np.tile([1.0, -2.0, 2.0], (len(s), 1))
    assert_same(run_metrics(tmp_path, t, path, start, goal, force), reference(t, path, start, goal, force))


def test_a_loop_that_misses(tmp_path):
    start, goal = np.array([0.1, 0.0, 0.3]), np.array([0.4, 0.0, 0.3])
    a = np.linspace(0, 2 * np.pi, 120)
    path = np.stack([0.1 + 0.1 * np.sin(a), 0.1 * (1 - np.cos(a)), np.full_like(a, 0.3)], 1)
    t, force = np.arange(120) * 0.01, np.zeros((120, 3))
    got = run_metrics(tmp_path, t, path, start, goal, force)
    assert_same(got, reference(t, path, start, goal, force))
    assert got["success"] is False and got["rmse_m"] is None


def test_bad_input_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"t": [0, 1], "path": [[0, 0, 0]], "start": [0, 0, 0], "goal": [1, 0, 0],
                               "workspace": WORKSPACE, "force": [[0, 0, 0], [0, 0, 0]]}))
    out = subprocess.run([TACTILE, "metrics", str(bad)], capture_output=True, text=True)
    assert out.returncode == 1
    assert out.stderr.count("\n") == 1 and "path samples" in out.stderr
