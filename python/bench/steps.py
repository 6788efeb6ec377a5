"""Env steps per second: the Python loop (numpy random actions through
harness.VecEnv.step, numpy observations and info back) against the same
loop run inside Rust (VecEnv._rust_loop: same envs, same action ranges,
observations stacked into the same buffers, no Python per step).

    python python/bench/steps.py [--suite suites/quick.yaml] [--num-envs 64] [--steps 200] [--threads N]

One "env step" is one decision (5 simulator steps of 0.1 s) of one env.
"""

import argparse
import pathlib
import time

import numpy as np

import harness

REPO = pathlib.Path(__file__).resolve().parents[2]


def measure(suite, num_envs, steps, threads):
    env = harness.VecEnv(suite, num_envs, seed=0, threads=threads)
    rng = np.random.default_rng(0)
    lo, hi = np.array([-4.0, -0.05]), np.array([3.0, 0.05])
    env.reset()
    for _ in range(5):  # warm the per-thread map caches
        env.step(rng.uniform(lo, hi, size=(num_envs, 2)))
    env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.uniform(lo, hi, size=(num_envs, 2)))
    py = steps * num_envs / (time.perf_counter() - t0)
    env.reset()
    rust = steps * num_envs / env._env._rust_loop(steps, 0)
    return py, rust


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default=str(REPO / "suites" / "quick.yaml"))
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    py, rust = measure(a.suite, a.num_envs, a.steps, a.threads)
    print(f"N={a.num_envs} steps={a.steps} threads={a.threads or 'all'}")
    print(f"python loop: {py:,.0f} env steps/s")
    print(f"rust loop:   {rust:,.0f} env steps/s")
    print(f"python overhead per batched step: {(1 / py - 1 / rust) * a.num_envs * 1e3:.3f} ms ({(rust / py - 1) * 100:.1f}%)")
    return py, rust


if __name__ == "__main__":
    main()
