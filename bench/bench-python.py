#!/usr/bin/env python3
"""Per-step cost of stepping crane-rl's environments from Python, beside the Rust VecEnv alone
and Gymnasium's own LunarLanderContinuous (Box2D), 16 envs batched, uniform random actions.

Rows (microseconds per env-step, median of --rounds rounds taken in turn):
- rust:   crane-rl's VecEnv stepped in a Rust loop (crane_rl._native.time_rust_steps);
- python: the same VecEnv through crane_rl.make_vec_env (SB3's VecEnv interface), one
          `step` call per batch from Python, actions drawn beforehand;
- gymnasium: gymnasium.make_vec("LunarLanderContinuous-v3", 16, vectorization_mode="sync"),
          for the lander only (Box2D, the environment the port follows).
The figure the binding is held to is python / rust (target: at most 2). Run it on an idle
machine (nothing else on the cores):
    ~/.venvs/crane-rl-py/bin/python bench/bench-python.py [--steps 2000] [--rounds 7]
"""

import argparse
import statistics
import time

import numpy as np

import crane_rl
from crane_rl import _native

N = 16


def python_steps(kind: str, steps: int) -> float:
    venv = crane_rl.make_vec_env(kind, N, seed=0)
    low, high = venv.action_space.low, venv.action_space.high
    rng = np.random.default_rng(0)
    acts = rng.uniform(low, high, size=(steps, N, low.size)).astype(np.float32)
    venv.reset()
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    return time.perf_counter() - t0


def gymnasium_steps(steps: int) -> float:
    import gymnasium as gym

    venv = gym.make_vec("LunarLanderContinuous-v3", num_envs=N, vectorization_mode="sync")
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(steps, N, 2)).astype(np.float32)
    venv.reset(seed=0)
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000, help="batched steps per measurement")
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args()
    try:
        import gymnasium.envs.box2d  # noqa: F401

        have_box2d = True
    except ImportError:
        have_box2d = False
    per_step = lambda s: s / (a.steps * N) * 1e6  # noqa: E731
    for kind in ("crane", "lunar"):
        rows = {"rust": [], "python": []}
        if kind == "lunar" and have_box2d:
            rows["gymnasium"] = []
        for _ in range(a.rounds):
            rows["rust"].append(per_step(_native.time_rust_steps(kind, N, a.steps)))
            rows["python"].append(per_step(python_steps(kind, a.steps)))
            if "gymnasium" in rows:
                rows["gymnasium"].append(per_step(gymnasium_steps(a.steps)))
        med = {k: statistics.median(v) for k, v in rows.items()}
        ratios = [p / r for p, r in zip(rows["python"], rows["rust"])]
        line = ", ".join(f"{k} {v:.2f} us" for k, v in med.items())
        print(f"{kind}, {N} envs: {line} per env-step; python / rust {statistics.median(ratios):.2f} "
              f"(pairs {min(ratios):.2f}-{max(ratios):.2f})"
              + (f"; gymnasium / python {med['gymnasium'] / med['python']:.2f}" if "gymnasium" in med else ""))


if __name__ == "__main__":
    main()
