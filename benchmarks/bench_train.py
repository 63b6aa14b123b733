"""Training throughput, collection and learning separately, in agent-steps per second.

``python benchmarks/bench_train.py [--num-envs 48] [--workers 2] [--steps 64]``

- collection: the rsl-rl VecEnv (``--workers`` simulation processes, LiDAR, link, PSTO) stepped
  with the actor sampling actions, as in training;
- learning: one PPO update (rsl-rl, epochs x mini-batches of the default preset) over the
  rollout just collected.

Reported per agent-step (one pursuer, one policy step).
"""

from __future__ import annotations

import argparse
import time

import torch

from psto_mj.training.config import make_config
from psto_mj.training.runner import TrainingRun


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--num-envs", type=int, default=48)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    cfg = make_config(
        "default", num_envs=args.num_envs, workers=args.workers, steps_per_env=args.steps, bc_episodes=0
    )
    run = TrainingRun(cfg, None, quiet=True)
    alg, env = run.runner.alg, run.env
    obs = env.get_observations()
    collect, learn = [], []
    try:
        for _ in range(args.rounds + 1):
            torch.set_num_threads(1)
            t0 = time.perf_counter()
            with torch.inference_mode():
                for _ in range(args.steps):
                    actions = alg.act(obs)
                    obs, rew, dones, extras = env.step(actions)
                    alg.process_env_step(obs, rew, dones, extras)
                alg.compute_returns(obs)
            t1 = time.perf_counter()
            torch.set_num_threads(cfg.learner_threads)
            alg.update()
            t2 = time.perf_counter()
            collect.append(t1 - t0)
            learn.append(t2 - t1)
    finally:
        run.close()
    samples = args.steps * args.num_envs
    c, lt = min(collect[1:]), min(learn[1:])  # round 0 warms up (first calls, allocations)
    print(
        f"{args.num_envs} rows ({args.num_envs // 2} worlds of 2), {args.workers} workers, "
        f"{args.steps} steps, {cfg.epochs} epochs x {cfg.mini_batches} mini-batches"
    )
    print("| phase | seconds per iteration | agent-steps/s |")
    print("|---|---|---|")
    print(f"| collection | {c:.2f} | {samples / c:.0f} |")
    print(f"| learning (PPO update) | {lt:.2f} | {samples / lt:.0f} |")
    print(f"| total | {c + lt:.2f} | {samples / (c + lt):.0f} |")


if __name__ == "__main__":
    main()
