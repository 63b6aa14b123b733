"""LiDAR cost per control step for 4 pursuers, next to the bare ray-cast floor of the same run.

``python benchmarks/bench_lidar.py [--repeats 500] [--pattern grid|livox]``

- ``bare``: ``mj_multiRay`` of each pursuer's rays against every geom (the 64 wall segments
  included), nothing else;
- ``lidar``: the simulator's :class:`psto_mj.tasks.lidar.Lidar` scan: ``mj_multiRay`` against
  obstacles and drones only, the wall and floor intersected analytically, noise, and the
  sensor-frame point clouds.

Pinned to one core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco
import numpy as np

from psto_mj.tasks import make_env
from psto_mj.tasks.lidar import sensor_origin


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=500)
    parser.add_argument("--pattern", default="grid", choices=("grid", "livox"))
    parser.add_argument("--cpu", type=int, default=0)
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    env = make_env(4, 9, 1.2, seed=0, **{"lidar.pattern": args.pattern})
    env.reset()
    for _ in range(5):
        env.step(np.zeros((4, 2)))
    model, data = env.physics.model.ptr, env.physics.data.ptr
    lidar = env.task._perception.lidar
    rng = np.random.default_rng(0)
    dirs = lidar.directions()
    gid, dist = np.zeros(len(dirs), np.int32), np.zeros(len(dirs))

    def bare() -> None:
        for body in lidar.body_ids:
            rot = data.xmat[body].reshape(3, 3)
            vec = (dirs @ rot.T).ravel()
            mujoco.mj_multiRay(
                model,
                data,
                sensor_origin(data, body),
                vec,
                None,
                1,
                int(body),
                gid,
                dist,
                None,
                len(dirs),
                lidar.cfg.r_max,
            )

    def scan() -> None:
        lidar.scan(model, data, rng)

    times = {"bare": [], "lidar": []}
    for _ in range(args.repeats):
        for name, fn in (("bare", bare), ("lidar", scan)):
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    b, s = statistics.median(times["bare"]), statistics.median(times["lidar"])
    print(f"4 pursuers x {len(dirs)} rays ({args.pattern}), 9 obstacles, one core, median of {args.repeats}")
    print("| bare mj_multiRay, all geoms (us) | simulated LiDAR (us) | ratio |")
    print("|---|---|---|")
    print(f"| {b * 1e6:.0f} | {s * 1e6:.0f} | {s / b:.2f} |")


if __name__ == "__main__":
    main()
