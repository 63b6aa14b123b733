"""Count how often the lookahead pincer leaves the pincer's command, and how often it changes its mind.

    python scripts/lookahead_choices.py lookahead@checkpoints/teacher_lookahead_m2/lookahead.json \
        --speed 1.6 --obstacles 6 --episodes 10

Flies ``--episodes`` 2-vs-1 episodes (exact states, the collision guard, the braking evader: the
teacher's world) and prints, over every pursuer-step with a plan, the share flown on a heading
other than the pincer's own command, the share whose choice differs from the step before, and
the captures. A demonstrator that switches on many steps gives labels a clone cannot follow.
"""

from __future__ import annotations

import argparse

import numpy as np

from psto_mj.policies import make_controller
from psto_mj.policies.lookahead import LookaheadPincer
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env


def count(spec: str, speed: float, obstacles: int, episodes: int, seed: int) -> dict[str, float]:
    """Shares of pursuer-steps off the pincer and with a changed choice, and the capture rate."""
    controller = make_controller(spec)
    if not isinstance(controller, LookaheadPincer):
        raise SystemExit(f"{spec!r} is not the lookahead pincer (lookahead or lookahead@FILE.json)")
    tally = {"steps": 0, "off": 0, "changed": 0}
    before: list[np.ndarray] = []

    def tally_step(env, ts, action) -> None:
        if action is None:  # the reset: no plan yet
            before.clear()
            return
        choice = controller.choice.copy()
        tally["off"] += int((choice >= 0).sum())
        if before:
            tally["changed"] += int((choice != before[0]).sum())
        tally["steps"] += len(choice)
        before[:] = [choice]

    captures = 0
    for episode in range(episodes):
        env = make_env(
            2,
            obstacles,
            speed,
            seed=seed + episode,
            perception=False,
            guard={"enabled": True},
            evader={"brake": True},
        )
        captures += run_episode(env, controller, callback=tally_step).outcome == "capture"
    steps, off, changed = tally["steps"], tally["off"], tally["changed"]
    return {
        "off_pincer": off / max(steps, 1),
        "changed": changed / max(steps, 1),
        "captures": captures / episodes,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("controller", help="lookahead, or lookahead@FILE.json / lookahead@'{...}'")
    parser.add_argument("--speed", type=float, default=1.6, help="evader speed, m/s (default 1.6)")
    parser.add_argument("--obstacles", type=int, default=6, help="obstacle count (default 6)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes (default 10)")
    parser.add_argument("--seed", type=int, default=100, help="seed of the first episode (default 100)")
    args = parser.parse_args(argv)
    r = count(args.controller, args.speed, args.obstacles, args.episodes, args.seed)
    print(
        f"{args.controller}: off the pincer {100 * r['off_pincer']:.0f} % of steps, choice changed on "
        f"{100 * r['changed']:.0f} %, captures {100 * r['captures']:.0f} % ({args.episodes} episodes)"
    )


if __name__ == "__main__":
    main()
