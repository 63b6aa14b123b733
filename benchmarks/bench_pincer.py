"""The intercept pincer's cost per control step, against the environment step it acts in.

``python benchmarks/bench_pincer.py [--steps 600] [--obstacles 9]``

The pincer labels every state of a DAgger round in the student's world, so its ``act`` adds to
each step of the LiDAR simulation. Both are timed on the same observations of one 2-vs-1 world
(LiDAR, link, PSTO on; one core): the pincer's ``act``, then ``env.step`` with its command.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from psto_mj.policies import make_controller
from psto_mj.tasks import make_config, make_env


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--obstacles", type=int, default=9)
    parser.add_argument("--cpu", type=int, default=0)
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    config = make_config(2, args.obstacles, 1.4, guard={"enabled": True}, evader={"brake": True})
    env = make_env(config=config, seed=0)
    rows = {}
    for spec in ("pincer", 'pincer@{"circulation": 2}'):
        policy = make_controller(spec)
        acting, stepping = [], []
        ts = env.reset()
        policy.reset(config)
        for _ in range(args.steps):
            if ts.last():
                ts = env.reset()
                policy.reset(config)
            t0 = time.perf_counter()
            action = policy.act(ts.observation)
            t1 = time.perf_counter()
            ts = env.step(action)
            stepping.append(time.perf_counter() - t1)
            acting.append(t1 - t0)
        rows[spec] = (statistics.median(acting) * 1e3, statistics.median(stepping) * 1e3)
    print(f"2-vs-1, {args.obstacles} obstacles, LiDAR + PSTO, {args.steps} control steps, one core")
    print("| controller | act, median (ms) | env.step, median (ms) | act / env.step |")
    print("|---|---|---|---|")
    for spec, (act, step) in rows.items():
        print(f"| `{spec}` | {act:.3f} | {step:.3f} | {act / step:.2f} |")


if __name__ == "__main__":
    main()
