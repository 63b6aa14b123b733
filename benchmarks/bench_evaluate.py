"""Evaluation throughput: episodes per second of a heuristic on 1 and N workers, local processes
and Ray workers, in the same run.

    python benchmarks/bench_evaluate.py [--episodes 60] [--workers 2] [--controller janosov]
        [--pursuers 2] [--obstacles 3] [--speed 1.2] [--backends local,ray] [--repeats 2]

Every measurement runs the same seeded episodes through :func:`psto_mj.evaluation.grid.run_grid`
(the records are checked equal). Local, 1 worker runs in-process after a warm-up episode
(imports and numba compilation done); local, N workers includes starting its processes, which
is what a user waits for. Ray runs on one local Ray instance of N CPUs, started before the
timing (its start-up is printed apart); its workers live as long as the instance, so after the
first grid they start warm. Backends alternate ``--repeats`` times; the table gives the median
rate and Ray's added wall-clock per episode against local at the same worker count.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=60, help="episodes per measurement")
    p.add_argument("--workers", type=int, default=2, help="workers of the parallel runs")
    p.add_argument("--controller", default="janosov")
    p.add_argument("--pursuers", type=int, default=2)
    p.add_argument("--obstacles", type=int, default=3)
    p.add_argument("--speed", type=float, default=1.2)
    p.add_argument("--backends", default="local,ray")
    p.add_argument("--repeats", type=int, default=2)
    return p.parse_args()


def main() -> None:
    args = _parse()
    from psto_mj.evaluation.grid import Condition, ControllerSpec, run_grid
    from psto_mj.evaluation.parallel import Backend

    spec = [ControllerSpec(args.controller, args.controller)]
    cond = [Condition(args.speed, args.obstacles, args.pursuers)]
    run_grid(spec, cond, 1, base_seed=12345)  # warm-up: numba compilation, first model compile
    backends = args.backends.split(",")
    rates: dict[tuple[str, int], list[float]] = {}
    reference, steps, ray_start = None, 0, None
    with contextlib.ExitStack() as stack:
        if "ray" in backends:
            from psto_mj.evaluation.cluster import session

            t0 = time.perf_counter()
            stack.enter_context(session(None, args.workers))
            ray_start = time.perf_counter() - t0
        for _ in range(args.repeats):
            for name in backends:
                for workers in (1, args.workers):
                    t0 = time.perf_counter()
                    records = run_grid(spec, cond, args.episodes, workers=workers, backend=Backend(name))
                    rates.setdefault((name, workers), []).append(len(records) / (time.perf_counter() - t0))
                    reference = reference or records
                    assert records == reference, "a backend changed the results"
                    steps = sum(r.steps for r in records)
    label = f"{args.controller}, {args.pursuers}-vs-1, {args.obstacles} obstacles, {args.speed:g} m/s"
    print(f"{label}: {args.episodes} episodes ({steps} policy steps), medians of {args.repeats}")
    if ray_start is not None:
        print(f"Ray start-up (local instance, {args.workers} CPUs): {ray_start:.1f} s, not in the table")
    print("| backend | workers | episodes/s | speed-up vs local, 1 | Ray's added ms per episode |")
    print("|---|---|---|---|---|")
    base = statistics.median(rates[(backends[0], 1)])
    for name in backends:
        for workers in (1, args.workers):
            rate = statistics.median(rates[(name, workers)])
            extra = ""
            if name == "ray" and ("local", workers) in rates:
                local = statistics.median(rates[("local", workers)])
                extra = f"{(1 / rate - 1 / local) * 1e3:+.0f}"
            print(f"| {name} | {workers} | {rate:.2f} | {rate / base:.2f}x | {extra} |")


if __name__ == "__main__":
    main()
