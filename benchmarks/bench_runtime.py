"""Evaluation throughput of a learned controller on torch against ONNX Runtime, in the same run.

    python benchmarks/bench_runtime.py [--controller psto] [--episodes 30] [--repeats 2]
        [--pursuers 2] [--obstacles 3] [--speed 1.6] [--cpu 0]

What ``python -m psto_mj.evaluate --runtime torch|onnx`` changes: the same seeded episodes
through :func:`psto_mj.evaluation.grid.run_grid`, in this process on one core, the two runtimes
alternating ``--repeats`` times after a warm-up episode each (imports, numba compilation, the
ONNX session). Prints the median episodes/s of each, their ratio, and how many episodes ended
alike (outcome and steps) and identically (the return to its fourth decimal too): the two run
the same network, to float rounding.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", default="psto", help="a learned controller (default: psto)")
    p.add_argument("--episodes", type=int, default=30, help="episodes per measurement")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--pursuers", type=int, default=2)
    p.add_argument("--obstacles", type=int, default=3)
    p.add_argument("--speed", type=float, default=1.6)
    p.add_argument("--cpu", type=int, default=0, help="the core to pin to")
    return p.parse_args()


def main() -> None:
    args = _parse()
    os.sched_setaffinity(0, {args.cpu})
    from psto_mj.evaluation.grid import Condition, ControllerSpec, run_grid
    from psto_mj.evaluation.parallel import single_threaded_torch

    single_threaded_torch()
    runtimes = ("torch", "onnx")
    specs = {rt: [ControllerSpec(args.controller, args.controller, runtime=rt)] for rt in runtimes}
    cond = [Condition(args.speed, args.obstacles, args.pursuers)]
    for rt in runtimes:
        run_grid(specs[rt], cond, 1, base_seed=12345, workers=1)  # warm-up
    rates: dict[str, list[float]] = {rt: [] for rt in runtimes}
    records = {}
    for _ in range(args.repeats):
        for rt in runtimes:
            t0 = time.perf_counter()
            records[rt] = run_grid(specs[rt], cond, args.episodes, workers=1)
            rates[rt].append(len(records[rt]) / (time.perf_counter() - t0))
    pairs = list(zip(records["torch"], records["onnx"], strict=True))
    alike = sum((a.outcome, a.steps) == (b.outcome, b.steps) for a, b in pairs)
    same = sum(a == b for a, b in pairs)  # EpisodeRecord: the return to its fourth decimal as well
    torch_rate, onnx_rate = (statistics.median(rates[rt]) for rt in runtimes)
    print(
        f"{args.controller}, {args.pursuers} pursuers, {args.obstacles} obstacles, {args.speed} m/s; "
        f"{args.episodes} episodes x {args.repeats}, one core"
    )
    print("| runtime | episodes/s (median) | vs torch |")
    print("|---|---|---|")
    print(f"| torch | {torch_rate:.2f} | 1.00x |")
    print(f"| ONNX Runtime | {onnx_rate:.2f} | {onnx_rate / torch_rate:.2f}x |")
    n = len(pairs)
    print(f"episodes alike (outcome, steps): {alike}/{n}; identical (and return): {same}/{n}")


if __name__ == "__main__":
    main()
