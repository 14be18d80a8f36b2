"""Speed of the Gymnasium environments: ``python benchmarks/gym.py [--quick]``.

    single_env_steps_per_s          KneeTracking-v0, one leg, random actions, 1 tick/step
    vector_subject_steps_per_s_<B>  the vector environment (one batch of B legs in the
                                    compiled engine), constant actions, 1 tick per step,
                                    serial kernel (the default) and threaded
    target                          vector env >= 100,000 subject-steps/s (issue 16)

Each figure is the best of three timed runs after a warm-up (the kernel compiled); the
load average before the run is printed, since other jobs on the machine slow it down.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

TARGET = 100_000  # subject-steps per second, vector env


def _best(fn, repeats=3):
    return min(fn() for _ in range(repeats))


def single(n_steps: int) -> float:
    import gymnasium as gym

    import nmes.gym  # noqa: F401

    env = gym.make("nmes/KneeTracking-v0")
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(n_steps)]
    for a in acts[:100]:
        env.step(a)

    def once():
        env.reset(seed=1)
        t0 = time.perf_counter()
        for a in acts:
            env.step(a)
        return time.perf_counter() - t0

    return n_steps / _best(once)


def vector(B: int, n_steps: int, threads: bool) -> float:
    from nmes.gym.knee import KneeTrackingVectorEnv

    env = KneeTrackingVectorEnv(B, threads=threads)
    env.reset(seed=0)
    a = np.full((B, 1), 30.0, dtype=np.float32)
    for _ in range(50):
        env.step(a)

    def once():
        env.reset(seed=1)
        t0 = time.perf_counter()
        for _ in range(n_steps):
            env.step(a)
        return time.perf_counter() - t0

    return B * n_steps / _best(once)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and sizes")
    args = ap.parse_args()
    out = {"load_average_before": os.getloadavg()[0], "cpus": os.cpu_count()}
    n = 500 if args.quick else 2000
    out["single_env_steps_per_s"] = round(single(n))
    for B in ((1024,) if args.quick else (256, 1024, 4096)):
        out[f"vector_subject_steps_per_s_{B}"] = round(vector(B, n, threads=False))
        out[f"vector_subject_steps_per_s_{B}_threads"] = round(vector(B, n, threads=True))
    best = max(v for k, v in out.items() if k.startswith("vector_"))
    out["target_vector_subject_steps_per_s"] = TARGET
    out["vector_meets_target"] = best >= TARGET
    for k, v in out.items():
        print(f"{k:<44} {v:,}" if isinstance(v, int) and not isinstance(v, bool) else
              f"{k:<44} {v}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
