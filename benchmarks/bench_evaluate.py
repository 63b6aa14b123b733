"""Evaluation throughput: episodes per second of a heuristic on 1 worker and on N workers, same run.

    python benchmarks/bench_evaluate.py [--episodes 60] [--workers 2] [--controller janosov]
        [--pursuers 2] [--obstacles 3] [--speed 1.2]

Both measurements run the same seeded episodes through :func:`psto_mj.evaluation.grid.run_grid`.
The 1-worker run is in-process after a warm-up episode (imports and numba compilation
done); the N-worker run includes starting its processes, which is what a user waits for.
Prints a markdown table row.
"""

from __future__ import annotations

import argparse
import time


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=60, help="episodes per measurement")
    p.add_argument("--workers", type=int, default=2, help="worker processes of the parallel run")
    p.add_argument("--controller", default="janosov")
    p.add_argument("--pursuers", type=int, default=2)
    p.add_argument("--obstacles", type=int, default=3)
    p.add_argument("--speed", type=float, default=1.2)
    return p.parse_args()


def main() -> None:
    args = _parse()
    from psto_mj.evaluation.grid import Condition, ControllerSpec, run_grid

    spec = [ControllerSpec(args.controller, args.controller)]
    cond = [Condition(args.speed, args.obstacles, args.pursuers)]
    run_grid(spec, cond, 1, base_seed=12345)  # warm-up: numba compilation, first model compile
    rates, steps = [], 0
    for workers in (1, args.workers):
        t0 = time.perf_counter()
        records = run_grid(spec, cond, args.episodes, workers=workers)
        rates.append(len(records) / (time.perf_counter() - t0))
        steps = sum(r.steps for r in records)
    print(
        "| controller | team, obstacles, speed | episodes (policy steps) | 1 worker, ep/s "
        f"| {args.workers} workers, ep/s | speed-up |"
    )
    print("|---|---|---|---|---|---|")
    print(
        f"| {args.controller} | {args.pursuers}-vs-1, {args.obstacles}, {args.speed:g} m/s "
        f"| {args.episodes} ({steps}) | {rates[0]:.2f} | {rates[1]:.2f} | {rates[1] / rates[0]:.2f}x |"
    )


if __name__ == "__main__":
    main()
