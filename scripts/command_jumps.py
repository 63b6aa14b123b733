"""How much a controller's command changes from one step to the next, in its own episodes.

    python scripts/command_jumps.py pincer@checkpoints/student_circ/pincer.json \
        --speed 1.4 --obstacles 9 --episodes 6

Flies ``--episodes`` 2-vs-1 episodes in the student's world (LiDAR, link, the collision guard,
the braking evader) and prints the mean over pursuer-steps of the squared change of each
pursuer's world-frame command, in speed-limit units, and the share of it in the largest 5 % of
the changes. A demonstrator whose command jumps from step to step gives labels a student cannot
follow; ``--no-spurious`` switches the LiDAR's spurious returns off to show how much of it they make.
"""

from __future__ import annotations

import argparse

import numpy as np

from psto_mj.geometry import heading_to_world, yaw_from_quat
from psto_mj.policies import make_controller
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env


def jumps(
    spec: str, speed: float, obstacles: int, episodes: int, seed: int, spurious: bool
) -> dict[str, float]:
    """Mean squared step change of the world-frame command (speed-limit units), the share of it
    in the top 5 % of the changes, and the capture rate."""
    controller = make_controller(spec)
    changes: list[np.ndarray] = []
    last: dict[str, np.ndarray] = {}

    def record(env, ts, action) -> None:
        if action is not None:
            world = heading_to_world(action, yaw_from_quat(last["quat"]))
            if "world" in last:
                changes.append(((world - last["world"]) / env.task.config.pursuer_max_speed) ** 2)
            last["world"] = world
        else:
            last.pop("world", None)
        last["quat"] = np.asarray(ts.observation["proprio"], dtype=np.float64)[:, :4]

    lidar = {} if spurious else {"lidar": {"spurious": [0.0, 0.0]}}
    captures = 0
    for episode in range(episodes):
        env = make_env(
            2, obstacles, speed, seed=seed + episode, guard={"enabled": True}, evader={"brake": True}, **lidar
        )
        captures += run_episode(env, controller, callback=record).outcome == "capture"
    d2 = np.concatenate(changes).sum(axis=1)
    top = np.sort(d2)[-max(len(d2) // 20, 1) :]
    return {
        "mean": float(d2.mean()),
        "top5_share": float(top.sum() / max(d2.sum(), 1e-12)),
        "captures": captures / episodes,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("controller", help="a controller spec, e.g. pincer@FILE.json")
    parser.add_argument("--speed", type=float, default=1.4, help="evader speed, m/s (default 1.4)")
    parser.add_argument("--obstacles", type=int, default=9, help="obstacle count (default 9)")
    parser.add_argument("--episodes", type=int, default=6, help="episodes (default 6)")
    parser.add_argument("--seed", type=int, default=200, help="seed of the first episode (default 200)")
    parser.add_argument("--no-spurious", action="store_true", help="a LiDAR without spurious returns")
    args = parser.parse_args(argv)
    r = jumps(args.controller, args.speed, args.obstacles, args.episodes, args.seed, not args.no_spurious)
    print(
        f"{args.controller}: mean squared step change {r['mean']:.3f} (speed-limit units), "
        f"{100 * r['top5_share']:.0f} % of it in the largest 5 %, captures {100 * r['captures']:.0f} % "
        f"({args.episodes} episodes)"
    )


if __name__ == "__main__":
    main()
