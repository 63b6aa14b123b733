"""Latency of the PSTO encoder on one core: ``encode`` of one frame and ``encode_batch`` of 4 agents.

    python benchmarks/bench_psto.py [--points 20000] [--repeats 2000] [--cpu 0]

The machine is noisy, so the same run also times a floor (one numba pass that reads the
frame and computes the ranges) and prints encode's median as a multiple of it.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from common import random_cloud

TARGET_MS = 0.5


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--points", type=int, default=20_000, help="LiDAR points per frame")
    p.add_argument("--repeats", type=int, default=2000, help="timed calls per measurement")
    p.add_argument("--agents", type=int, default=4, help="agents for encode_batch")
    p.add_argument("--cpu", type=int, default=0, help="core to pin the process to")
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args()


def _time(fn, repeats: int) -> np.ndarray:
    """Per-call seconds of fn() after a warm-up (the first call compiles or loads the numba cache)."""
    for _ in range(max(10, repeats // 20)):
        fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = time.perf_counter_ns() - t0
    return out * 1e-9


def main() -> None:
    args = _parse()
    # Before numba is imported: it reads the thread count once, at import.
    os.environ["NUMBA_NUM_THREADS"] = "1"
    os.sched_setaffinity(0, {args.cpu})

    from numba import njit

    from psto_mj.perception.psto import PSTOConfig, encode, encode_batch, extrapolate_constant_velocity

    @njit(cache=False)
    def floor_pass(pts):
        acc = 0.0
        for i in range(pts.shape[0]):
            x, y, z = np.float64(pts[i, 0]), np.float64(pts[i, 1]), np.float64(pts[i, 2])
            acc += np.sqrt(x * x + y * y + z * z)
        return acc

    cfg = PSTOConfig()
    rng = np.random.default_rng(args.seed)
    frames = [random_cloud(rng, args.points, (-15.0, 25.0), nan_fraction=0.01) for _ in range(args.agents)]
    k = np.arange(cfg.horizon + 1)[:, None]
    evader = np.array([3.0, 1.0, 0.5]) + k * np.array([0.1, 0.05, 0.0])
    teammates = extrapolate_constant_velocity(
        rng.uniform(-5, 5, (3, 3)), rng.uniform(-1, 1, (3, 3)), cfg.horizon, cfg.step_dt
    )
    lidar_b = np.stack(frames)
    evader_b = np.stack([evader] * args.agents)
    team_b = np.stack([teammates] * args.agents)

    floor = _time(lambda: floor_pass(frames[0]), args.repeats)
    one = _time(lambda: encode(frames[0], evader, teammates, cfg), args.repeats)
    batch = _time(lambda: encode_batch(lidar_b, evader_b, team_b, cfg), args.repeats)

    def ms(a: np.ndarray, q: float) -> float:
        return float(np.quantile(a, q) * 1e3)

    fl = ms(floor, 0.5)
    print(f"cpu {args.cpu}, NUMBA_NUM_THREADS=1, {args.points} points/frame, {args.repeats} repeats")
    print(f"floor (read + range only): median {fl:.4f} ms")
    print(
        f"encode:             median {ms(one, 0.5):.4f} ms  p90 {ms(one, 0.9):.4f} ms  "
        f"({ms(one, 0.5) / fl:.1f}x floor; target {TARGET_MS} ms)"
    )
    print(
        f"encode_batch({args.agents}):    median {ms(batch, 0.5):.4f} ms  p90 {ms(batch, 0.9):.4f} ms  "
        f"({ms(batch, 0.5) / args.agents:.4f} ms/agent)"
    )
    ok = "yes" if ms(one, 0.9) <= TARGET_MS else "NO"
    print()
    header = ["points", "encode median (ms)", "encode p90 (ms)", f"batch x{args.agents} median (ms)"]
    header += ["batch p90 (ms)", "per agent (ms)", "floor (ms)", f"p90 <= {TARGET_MS} ms"]
    row = [str(args.points)] + [f"{v:.3f}" for v in (ms(one, 0.5), ms(one, 0.9), ms(batch, 0.5))]
    row += [f"{v:.3f}" for v in (ms(batch, 0.9), ms(batch, 0.5) / args.agents, fl)] + [ok]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
