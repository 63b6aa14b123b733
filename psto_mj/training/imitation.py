"""How closely a student follows a labeller on the states it visits.

``python -m psto_mj.training.imitation --help``.

The student flies (the full simulation, as in a DAgger round); in every visited state the
labeller says what it would have done, and the student's command there is compared with it:
the mean squared error per component in speed-limit units (the warm start's ``action_mse``, but
on episodes it did not fit) and the share of commands more than 60 degrees off the label's direction. One
row per team size, so an imitation that fails with larger teams shows as such.

    python -m psto_mj.training.imitation checkpoints/student_circ_r2/model_1.pt \\
        pincer@checkpoints/student_circ/pincer.json --team-sizes 2,3,4 --speed 2.0 --obstacles 3
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from psto_mj.cli import add_override_flag, fail, parse_assignments, parse_list
from psto_mj.policies.compat import PolicyLoadError
from psto_mj.policies.learned import LearnedPolicy
from psto_mj.tasks import make_config
from psto_mj.training.curriculum import Stage
from psto_mj.training.warm_start import collect

OFF_COS = 0.5
"""A command counts as off-direction when its cosine to the label is below this (60 degrees)."""


def imitation_error(
    student: str,
    labeler: str,
    stage: Stage,
    episodes: int,
    overrides: dict[str, Any],
    workers: int = 1,
    seed: int = 77,
) -> dict[str, float]:
    """The student's error against ``labeler`` over ``episodes`` episodes of ``stage`` it flies.

    Returns ``rows``, ``captures`` (the student's), ``mse`` (per command component, in
    speed-limit units squared), ``off_direction`` (share of rows), and the mean command speeds
    ``student_speed`` and ``label_speed`` (m/s), both clipped to the speed limit as the
    simulator applies them (a student whose file says full speed: its commands at the limit).
    """
    policy = LearnedPolicy(student)
    demos = collect(student, [stage], episodes, overrides, workers, seed, 0.99, False, labeler=labeler)
    vp = make_config(stage.team_size, stage.obstacles[0], stage.speed[0], **overrides).pursuer_max_speed
    groups = {"psto": demos.psto.astype(np.float32), "proprio": demos.proprio}
    groups.update(critic=demos.critic, intent=demos.intent)
    act = policy.flown(policy.act_groups(groups), vp)  # the commands as the student flies them
    label = demos.action.astype(np.float64)
    norms = np.linalg.norm(act, axis=1) * np.linalg.norm(label, axis=1)
    cos = np.sum(act * label, axis=1) / np.maximum(norms, 1e-9)
    return {
        "rows": len(label),
        "captures": demos.outcomes.count("capture"),
        "mse": float((((act - label) / vp) ** 2).mean()),
        "off_direction": float(np.mean(cos < OFF_COS)),
        "student_speed": float(np.linalg.norm(act, axis=1).mean()),
        "label_speed": float(np.linalg.norm(label, axis=1).mean()),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.training.imitation",
        description="A student's action error against a labeller on the states it visits, per team size.",
    )
    parser.add_argument("student", help="the student's checkpoint or policy file (it flies)")
    parser.add_argument(
        "labeler", help="what labels its states: a controller name, NAME@PARAMS.json or a policy file"
    )
    parser.add_argument(
        "--team-sizes", default="2,3,4", help="comma-separated pursuers per team (default 2,3,4)"
    )
    parser.add_argument("--speed", type=float, default=2.0, help="evader speed, m/s (default 2.0)")
    parser.add_argument("--obstacles", type=int, default=3, help="obstacles per episode (default 3)")
    parser.add_argument("--capture-radius", type=float, default=1.4, help="m (default 1.4)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per team size (default 20)")
    parser.add_argument(
        "--seed", type=int, default=77, help="episode seed, apart from the evaluation's (default 77)"
    )
    parser.add_argument("--workers", type=int, default=1, help="simulation processes (default 1)")
    add_override_flag(parser, "TaskConfig field for every episode, e.g. evader.brake=true (repeatable)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per team size")
    args = parser.parse_args(argv)
    sizes = parse_list(parser, "--team-sizes", args.team_sizes, int, "integers, e.g. 2,3,4")
    try:
        overrides = parse_assignments(args.override, "--override")
        stages = [
            Stage(n, (args.speed, args.speed), (args.obstacles, args.obstacles), args.capture_radius)
            for n in sizes
        ]
        if args.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
    except ValueError as err:
        fail(parser, str(err))
    for stage in stages:
        try:
            row = imitation_error(
                args.student, args.labeler, stage, args.episodes, overrides, args.workers, args.seed
            )
        except (PolicyLoadError, FileNotFoundError, ValueError) as err:
            fail(parser, str(err))
        row = {"team_size": stage.team_size, **row}
        if args.json:
            print(json.dumps(row))
        else:
            print(
                f"{stage.team_size} pursuers: {row['rows']} rows, "
                f"{row['captures']}/{args.episodes} captures, "
                f"mse {row['mse']:.4f}, off-direction {100 * row['off_direction']:.1f} %, "
                f"speed {row['student_speed']:.3f} against the label's {row['label_speed']:.3f} m/s",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
