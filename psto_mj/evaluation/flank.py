"""How the pursuers stand around the evader: the flank angle of each episode.

``python -m psto_mj.evaluation.flank --controller teacher,psto --evader-speed 1.6 --obstacles 3
[--pursuers 2] [--episodes 12] [--seed 0] [--skip 20]``

A step's flank angle is, averaged over the pursuers, the angle at the evader between a pursuer
and its closest teammate: pi when two pursuers flank the evader from opposite sides, near 0 when
they run abreast behind it. It is the reward's formation term measured at the evader
(``reward.formation=evader``), so the two cannot disagree. An evader faster than its pursuers is
cornered from more than one side; a controller whose flank angle stays low trails it.

The episodes are the evaluation's (the seeds of ``python -m psto_mj.evaluate`` with the same
``--seed``), so every controller meets the same layouts; the first ``--skip`` steps (the spawn,
2 s by default) are left out of the mean.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from psto_mj.cli import ENV_FLAGS, fail, flag_error, measurement_parser
from psto_mj.evaluation.grid import Condition, episode_seed
from psto_mj.tasks.config import RewardConfig
from psto_mj.tasks.rewards import dense_terms

AT_EVADER = RewardConfig(formation="evader")


def flank_angle(pursuers: np.ndarray, evader: np.ndarray) -> float:
    """Mean angle (rad) at ``evader`` (2,) between each of ``pursuers`` (N, 2) and its closest
    teammate; nan for fewer than two pursuers."""
    n = len(pursuers)
    if n < 2:
        return math.nan
    still = np.zeros((n, 2))
    terms = dense_terms(pursuers, still, evader, np.zeros(2), np.full(n, np.inf), AT_EVADER)
    return float(terms["formation"])


@dataclass(frozen=True)
class FlankRow:
    """One controller's episodes: the mean flank angle (degrees) and how they ended."""

    controller: str
    episodes: int
    flank_deg: float
    outcomes: dict[str, int]


def measure(controller: str, cond: Condition, episodes: int, seed: int = 0, skip: int = 20) -> FlankRow:
    """Run ``controller`` on the evaluation's episodes of ``cond`` and average their flank angles."""
    from psto_mj.policies import make_controller
    from psto_mj.policies.rollout import run_episode
    from psto_mj.tasks import make_config, make_env

    env = make_env(config=make_config(cond.team_size, cond.obstacles, cond.speed), seed=0)
    policy = make_controller(controller)
    per_episode, outcomes = [], Counter()
    for ep in range(episodes):
        angles: list[float] = []

        def record(env, ts, action, angles: list[float] = angles) -> None:
            pos = env.task.state.pos[:, :2]  # pursuers first, the evader last
            angles.append(flank_angle(pos[:-1], pos[-1]))

        result = run_episode(env, policy, seed=episode_seed(cond, ep, seed), callback=record)
        outcomes[result.outcome] += 1
        if len(angles) > skip:
            per_episode.append(float(np.mean(angles[skip:])))
    mean = math.degrees(float(np.mean(per_episode))) if per_episode else math.nan
    return FlankRow(controller, episodes, mean, dict(outcomes))


def table(rows: Sequence[FlankRow]) -> str:
    """Markdown: controller, mean flank angle, and the episodes' outcomes."""
    kinds = ("capture", "collision", "timeout", "escape")
    lines = [
        "| controller | flank angle (deg) | " + " | ".join(kinds) + " |",
        "|---|---|" + "---|" * len(kinds),
    ]
    for r in rows:
        counts = " | ".join(str(r.outcomes.get(k, 0)) for k in kinds)
        lines.append(f"| {r.controller} | {r.flank_deg:.0f} | {counts} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = measurement_parser("python -m psto_mj.evaluation.flank", __doc__, episodes=12)
    parser.add_argument("--skip", type=int, default=20, help="first steps left out (default: 20)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.skip < 0:
        fail(parser, "--episodes must be >= 1 and --skip >= 0")
    if args.pursuers < 2:
        fail(parser, "--pursuers: the flank angle needs a team of at least 2")
    cond = Condition(args.evader_speed, args.obstacles, args.pursuers)
    rows = []
    for name in args.controller.split(","):
        try:
            rows.append(measure(name, cond, args.episodes, args.seed, args.skip))
        except ValueError as err:
            fail(parser, flag_error(err, "TaskConfig", ENV_FLAGS, "--controller"))
        except FileNotFoundError as err:
            fail(parser, f"--controller: {err}")
    sys.stdout.write(table(rows) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
