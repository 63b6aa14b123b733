"""Environment control steps per second against the physical floor measured in the same run.

``python benchmarks/bench_env.py [--pursuers 4] [--obstacles 9] [--steps 1200] [--rounds 12]``

Two configurations of the composer pursuit task (4 pursuers + evader, 9 obstacles):

- ``flight``: perception off (no LiDAR, link or PSTO); the floor is ``substeps`` raw
  ``mujoco.mj_step`` calls on the same model and state. Composer, the flight controllers, the
  evader and the rewards come on top; reported against 1.5x.
- ``full``: LiDAR, radio link, Kalman filters, prediction and PSTO on; the floor adds the bare
  ray casts (``mj_multiRay`` of every pursuer's pattern against all geoms, the wall included).
  Target: at most 1.2x.

The process pins itself to one core, so the figures are single-core. Environment and floor are
timed in alternating blocks; the table gives medians over blocks (the ratio is the median of the
per-block ratios).
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from psto_mj.tasks import make_env
from psto_mj.tasks.lidar import lidar_origins

TARGETS = {"flight": 1.5, "full": 1.2}


def _time_env(env, steps: int, rng: np.random.Generator) -> float:
    """Seconds per control step of ``env.step`` with a random-walk command (resets untimed)."""
    n = env.task.num_pursuers
    action = np.zeros((n, 2))
    elapsed, done = 0.0, 0
    while done < steps:
        action = np.clip(action + rng.normal(0, 0.1, action.shape), -0.8, 0.8)
        t0 = time.perf_counter()
        ts = env.step(action)
        elapsed += time.perf_counter() - t0
        done += 1
        if ts.last():
            env.reset()
    return elapsed / steps


def _physics_floor(env, steps: int) -> float:
    """Seconds per control step of substeps x mj_step from the env's current (flying) state.

    The state is restored before every control step (untimed): held rotor commands would
    otherwise let the drones drift into floor contacts, which triple mj_step's cost."""
    model, data = env.physics.model.ptr, env.physics.data.ptr
    scratch = mujoco.MjData(model)
    n_sub = env.task.config.substeps
    elapsed = 0.0
    for _ in range(steps):
        mujoco.mj_copyData(scratch, model, data)
        t0 = time.perf_counter()
        for _ in range(n_sub):
            mujoco.mj_step(model, scratch)
        elapsed += time.perf_counter() - t0
    return elapsed / steps


def _ray_floor(env, steps: int) -> float:
    """Seconds per control step of every pursuer's rays cast with mj_multiRay against all geoms."""
    model, data = env.physics.model.ptr, env.physics.data.ptr
    lidar = env.task._perception.lidar
    dirs = lidar.directions()
    geomid = np.zeros(len(dirs), np.int32)
    dist = np.zeros(len(dirs))
    t0 = time.perf_counter()
    for _ in range(steps):
        for body in lidar.body_ids:
            rot = data.xmat[body].reshape(3, 3)
            origin = lidar_origins(data.xpos[body], rot)
            vec = (dirs @ rot.T).ravel()
            mujoco.mj_multiRay(
                model, data, origin, vec, None, 1, int(body), geomid, dist, None, len(dirs), 10.0
            )
    return (time.perf_counter() - t0) / steps


def main() -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=fmt)
    parser.add_argument("--pursuers", type=int, default=4)
    parser.add_argument("--obstacles", type=int, default=9)
    parser.add_argument("--steps", type=int, default=1200, help="timed control steps per configuration")
    parser.add_argument("--rounds", type=int, default=12, help="interleaved env / floor blocks")
    parser.add_argument("--cpu", type=int, default=0, help="core to pin to")
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.cpu})

    rows = []
    for name, overrides in (("flight", {"perception": False}), ("full", {})):
        env = make_env(args.pursuers, args.obstacles, 1.2, seed=0, **overrides)
        rng = np.random.default_rng(0)
        env.reset()
        _time_env(env, 50, rng)  # warm-up: numba caches, first compile
        # Interleaved blocks: the machine is shared, and a slow spell then lands on both the
        # environment and its floor instead of skewing the ratio.
        block = max(args.steps // args.rounds, 1)
        per_step, floor = [], []
        for _ in range(args.rounds):
            per_step.append(_time_env(env, block, rng))
            f = _physics_floor(env, block)
            if name == "full":
                f += _ray_floor(env, block)
            floor.append(f)
        ratios = np.array(per_step) / np.array(floor)
        rows.append((name, float(np.median(per_step)), float(np.median(floor)), float(np.median(ratios))))
        env.close()

    print(f"{args.pursuers} pursuers + evader, {args.obstacles} obstacles, one core")
    print("| configuration | env step (us) | steps/s | floor (us) | ratio | target |")
    print("|---|---|---|---|---|---|")
    for name, per_step, floor, ratio in rows:
        label = "physics (substeps x mj_step)" if name == "flight" else "physics + bare ray casts"
        target = TARGETS[name]
        print(
            f"| {name} (floor: {label}) | {per_step * 1e6:.0f} | {1 / per_step:.0f} | {floor * 1e6:.0f} | "
            f"{ratio:.2f} | <= {target} |"
        )


if __name__ == "__main__":
    main()
