"""How much an episode's outcome depends on small changes of the pursuers' commands.

``python -m psto_mj.evaluation.sensitivity --controller psto --pursuers 2 --obstacles 6
--evader-speed 2.0 [--episodes 30] [--points 3] [--deviation 0.4] [--epsilon 0.02] [--hold 10]
[--seed 0] [--workers 2] [--override evader.brake=true] [--out FILE.json]``

The controller flies each episode once (the evaluation's episodes: the seeds of ``python -m
psto_mj.evaluate`` with the same ``--seed``). At ``--points`` random steps ``t0`` of it the same
episode is flown again: its recorded commands up to ``t0`` (the task and MuJoCo are
deterministic for a seed, so the replay is exact), then the controller's commands turned by a
held angle per pursuer for ``--hold`` steps, then the controller alone. Three turns are flown:
``epsilon`` (N(0, epsilon) rad a pursuer: a change no policy could mean), ``deviation``
(N(0, deviation)), and the same deviation plus another epsilon.

An episode's score is its capture time, ``episode_steps`` where it did not capture. The report
gives, for each pair, how often the score changes and by how much: if a tiny turn moves it
about as much as a large one, the outcome is chaotic in the commands, and whether one rollout
from a state caught sooner says little about the action taken there. The correlation of a large
turn's gain with its gain in a replicate (both flights turned by another tiny angle) measures how
much of one rollout's verdict is the action's. That bounds what credit from single outcomes can
learn (rollout selection, the variance of a return under PPO).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.cli import ENV_FLAGS, add_override_flag, fail, flag_error, measurement_parser, parse_assignments
from psto_mj.evaluation.grid import Condition, episode_seed
from psto_mj.evaluation.parallel import map_jobs
from psto_mj.geometry import heading_to_world
from psto_mj.policies.base import Controller, flight_config, flight_task

PAIRS = {
    "tiny": ("base", "tiny"),
    "deviation": ("base", "deviation"),
    "deviation vs deviation + tiny": ("deviation", "deviation_tiny"),
}
"""The compared scores: the controller's own against a tiny turn, against a large one, and a
large turn against itself plus a tiny one."""


class Turned(Controller):
    """``inner`` with its episode replayed: the commands ``prefix`` first, then ``inner``'s
    commands turned by ``angles`` (one per pursuer, rad) for ``hold`` steps, then ``inner``'s."""

    def __init__(self, inner: Controller, prefix: Sequence[np.ndarray] = (), angles=None, hold: int = 0):
        self.inner, self.prefix, self.angles, self.hold = inner, list(prefix), angles, hold
        self.commands: list[np.ndarray] = []

    def reset(self, config) -> None:
        super().reset(config)
        self.inner.reset(config)
        self.commands = []

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        t, t0 = len(self.commands), len(self.prefix)
        # The inner controller sees every observation, so one with memory is where it was.
        command = np.asarray(self.inner.act(obs), dtype=np.float64)
        if t < t0:
            command = self.prefix[t]
        elif self.angles is not None and t < t0 + self.hold:
            command = heading_to_world(command, self.angles)  # a rotation by the angles
        self.commands.append(command)
        return command


@dataclass(frozen=True)
class Point:
    """One branch point: the step it branched at and the four scores (capture time, or the
    episode's length where it did not capture)."""

    episode: int
    t0: int
    base: int
    tiny: int
    deviation: int
    deviation_tiny: int
    captured: tuple[bool, bool, bool, bool]
    """Whether each of the four flights captured, in the order of the scores."""


_CACHE: dict[str, Any] = {}


def world(controller_name: str, cond: Condition, overrides: dict[str, Any]) -> tuple[Controller, Any]:
    """The controller and the environment of ``cond`` it flies in (its own task overrides, the
    user's ``overrides`` on top); the last one built is kept for the next call in this process."""
    from psto_mj.policies import make_controller
    from psto_mj.tasks import make_env

    key = json.dumps([controller_name, asdict(cond), overrides])
    if key not in _CACHE:
        _CACHE.clear()  # one condition per run: keep one world
        controller = make_controller(controller_name)
        config = flight_config(flight_task(controller, overrides), cond.team_size, cond.obstacles, cond.speed)
        _CACHE[key] = (controller, make_env(config=config, seed=0))
    return _CACHE[key]


def _episode(job: tuple) -> list[Point]:
    """Fly one episode and its branches (a module-level function, for worker processes)."""
    from psto_mj.policies.rollout import run_episode

    controller_name, cond, episode, seed, points, deviation, epsilon, hold, overrides = job
    controller, env = world(controller_name, cond, json.loads(overrides))
    ep_seed = episode_seed(cond, episode, seed)
    limit = env.task.config.episode_steps

    def fly(turned: Turned) -> tuple[int, bool]:
        r = run_episode(env, turned, seed=ep_seed)
        return (r.steps, True) if r.outcome == "capture" else (limit, False)

    own = Turned(controller)
    base = fly(own)
    rng = np.random.default_rng([ep_seed, 1])
    starts = np.arange(0, max(len(own.commands) - hold, 1))
    out = []
    for t0 in np.sort(rng.choice(starts, size=min(points, len(starts)), replace=False)):
        prefix = own.commands[:t0]
        turn, tiny, tiny2 = (
            rng.normal(0.0, s, env.task.config.num_pursuers) for s in (deviation, epsilon, epsilon)
        )
        flights = [base] + [fly(Turned(controller, prefix, a, hold)) for a in (tiny, turn, turn + tiny2)]
        scores, captured = zip(*flights, strict=True)
        out.append(Point(episode, int(t0), *scores, captured=captured))
    return out


def measure(
    controller: str,
    cond: Condition,
    episodes: int,
    seed: int = 0,
    points: int = 3,
    deviation: float = 0.4,
    epsilon: float = 0.02,
    hold: int = 10,
    overrides: dict[str, Any] | None = None,
    workers: int | None = 1,
) -> list[Point]:
    """The branch points of ``episodes`` episodes of ``cond`` (``overrides``: TaskConfig fields,
    applied on top of the controller's own task overrides)."""
    text = json.dumps(overrides or {})
    jobs = [(controller, cond, ep, seed, points, deviation, epsilon, hold, text) for ep in range(episodes)]
    return [p for res in map_jobs(_episode, jobs, workers) for p in res]


def summarize(points: Sequence[Point]) -> dict[str, dict[str, float]]:
    """Per pair of :data:`PAIRS`: the share of points whose score changed, the mean absolute
    change (steps), and the share where one captured and the other did not; plus the correlation
    of the large turn's gain with its gain in a replicate: the tiny turn against the large turn plus
    another tiny one (near 1: the gain is the turn's; near 0: chance)."""
    if not points:
        raise ValueError("no branch points to summarize (episodes too short for --hold?)")
    fields = ("base", "tiny", "deviation", "deviation_tiny")
    s = {f: np.array([getattr(p, f) for p in points], float) for f in fields}
    caught = {f: np.array([p.captured[i] for p in points]) for i, f in enumerate(fields)}
    out: dict[str, dict[str, float]] = {}
    for name, (a, b) in PAIRS.items():
        diff = s[a] - s[b]
        flips = caught[a] != caught[b]
        out[name] = {
            "changed": float(np.mean(diff != 0)),
            "mean_abs": float(np.mean(np.abs(diff))),
            "flips": float(np.mean(flips)),
        }
    gain, gain_tiny = s["base"] - s["deviation"], s["tiny"] - s["deviation_tiny"]
    corr = float(np.corrcoef(gain, gain_tiny)[0, 1]) if gain.std() > 0 and gain_tiny.std() > 0 else math.nan
    out["gain"] = {"correlation": corr, "mean": float(gain.mean())}
    return out


def table(summary: dict[str, dict[str, float]], n: int) -> str:
    """Markdown: the pairs' changes, and the gains' correlation."""
    lines = [
        f"| compared ({n} branch points) | score changed | mean change (steps) | capture flipped |",
        "|---|---|---|---|",
    ]
    for name in PAIRS:
        r = summary[name]
        lines.append(
            f"| {name} | {100 * r['changed']:.0f} % | {r['mean_abs']:.1f} | {100 * r['flips']:.0f} % |"
        )
    g = summary["gain"]
    lines.append("")
    lines.append(
        f"Mean gain of the large turn: {g['mean']:+.1f} steps; its correlation with the same turn's "
        f"gain in a replicate (both flights turned a little more): {g['correlation']:.2f}."
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = measurement_parser("python -m psto_mj.evaluation.sensitivity", __doc__, episodes=30)
    parser.add_argument("--points", type=int, default=3, help="branch points an episode (default: 3)")
    parser.add_argument(
        "--deviation", type=float, default=0.4, help="large turn's spread, rad (default: 0.4)"
    )
    parser.add_argument("--epsilon", type=float, default=0.02, help="tiny turn's spread, rad (default: 0.02)")
    parser.add_argument("--hold", type=int, default=10, help="steps a turn is held (default: 10)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default: 1)")
    parser.add_argument("--out", type=Path, help="also write the points and the summary as JSON")
    add_override_flag(parser, "TaskConfig field for the episodes (repeatable), e.g. evader.brake=true")
    args = parser.parse_args(argv)
    if min(args.episodes, args.points, args.hold, args.workers) < 1:
        fail(parser, "--episodes, --points, --hold and --workers must be >= 1")
    if not (args.deviation > 0 and args.epsilon > 0):
        fail(parser, "--deviation and --epsilon must be > 0 (rad)")
    try:
        overrides = parse_assignments(args.override, "--override")
        cond = Condition(args.evader_speed, args.obstacles, args.pursuers)
        points = measure(
            args.controller,
            cond,
            args.episodes,
            args.seed,
            args.points,
            args.deviation,
            args.epsilon,
            args.hold,
            overrides,
            args.workers,
        )
    except ValueError as err:
        fail(parser, flag_error(err, "TaskConfig", ENV_FLAGS, "--override"))
    except FileNotFoundError as err:
        fail(parser, f"--controller: {err}")
    summary = summarize(points)
    sys.stdout.write(table(summary, len(points)) + "\n")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        record = {
            "command": "python -m psto_mj.evaluation.sensitivity " + " ".join(argv or sys.argv[1:]),
            "summary": summary,
            "points": [asdict(p) for p in points],
        }
        args.out.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
