"""The evaluation grid: conditions, controllers, episode seeds, running every cell and its metrics.

An episode's seed depends only on (speed, obstacles, team size, episode index, base seed), so
every controller meets the same initial layouts (a paired comparison) and the results are the
same whatever the number of workers. A worker builds one environment per condition and reseeds
it per episode: compiling the MuJoCo model costs about as much as an episode.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from psto_mj.evaluation.metrics import ConditionMetrics, aggregate
from psto_mj.evaluation.paper import paper_value
from psto_mj.evaluation.parallel import LOCAL, Backend, EnvCache, map_jobs, single_threaded_torch
from psto_mj.policies.base import controller_task, flight_config

CHUNK = 5
"""Episodes per job sent to a worker: small enough to balance the load and show progress."""
ENV_CACHE = 3
"""Environments a worker keeps; jobs go out condition by condition, so few are live at once."""


@dataclass(frozen=True)
class Condition:
    """One cell of the grid."""

    speed: float
    obstacles: int
    team_size: int


@dataclass(frozen=True)
class ControllerSpec:
    """A controller as the tables name it, what builds it, and the paper's column for it."""

    label: str
    source: str
    """What :func:`psto_mj.policies.make_controller` takes: a name or a policy path."""
    paper: str | None = None
    task_overrides: str = "{}"
    """TaskConfig overrides (JSON) the controller needs, e.g. the PSTO grid a policy was trained with."""
    runtime: str = "torch"
    """What a learned controller acts through (``make_controller(source, runtime)``): torch or onnx."""

    def reference(self, cond: Condition) -> tuple[float, float | None] | None:
        """The paper's (SR %, CT steps) for this controller in ``cond``; None where it has no such cell."""
        return paper_value(self.paper, cond.speed, cond.obstacles, cond.team_size) if self.paper else None


@dataclass
class EpisodeRecord:
    """One evaluated episode (a line of ``episodes.jsonl``)."""

    controller: str
    speed: float
    obstacles: int
    team_size: int
    episode: int
    seed: int
    outcome: str
    steps: int
    episode_return: float
    collided_with: list[str] = dataclasses.field(default_factory=list)

    @property
    def condition(self) -> Condition:
        return Condition(self.speed, self.obstacles, self.team_size)


Metrics = dict[tuple[str, Condition], ConditionMetrics]
"""Metrics per (controller label, condition)."""


def episode_seed(cond: Condition, episode: int, base_seed: int = 0) -> int:
    """The seed of episode ``episode`` in ``cond``: independent of the controller and the worker."""
    entropy = [base_seed, round(cond.speed * 1000), cond.obstacles, cond.team_size, episode]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


# ---------------------------------------------------------------------------- running episodes
@dataclass(frozen=True)
class _Job:
    controller: ControllerSpec
    condition: Condition
    episodes: tuple[int, ...]
    base_seed: int
    overrides: str
    """JSON of the run's TaskConfig overrides (hashable, picklable)."""


# Per process: a worker keeps what it built across the jobs it is sent.
_ENVS = EnvCache(ENV_CACHE)
_CONTROLLERS: dict[tuple[str, str], Any] = {}


def cell_config(spec: ControllerSpec, cond: Condition, overrides: dict[str, Any]) -> Any:
    """The TaskConfig ``spec`` flies ``cond`` in: its own task, the run's ``overrides`` on top."""
    task = controller_task(json.loads(spec.task_overrides), overrides)
    return flight_config(task, cond.team_size, cond.obstacles, cond.speed)


def _run_job(job: _Job) -> list[EpisodeRecord]:
    from psto_mj.policies import make_controller
    from psto_mj.policies.rollout import run_episode
    from psto_mj.tasks import make_env

    cond, spec = job.condition, job.controller

    def build() -> Any:
        return make_env(config=cell_config(spec, cond, json.loads(job.overrides)), seed=0)

    env = _ENVS.get((cond, job.overrides, spec.task_overrides), build)
    key = (spec.source, spec.runtime)
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = make_controller(spec.source, spec.runtime)
    controller = _CONTROLLERS[key]
    out = []
    for ep in job.episodes:
        seed = episode_seed(cond, ep, job.base_seed)
        r = run_episode(env, controller, seed=seed)
        fields = (r.outcome, r.steps, round(r.episode_return, 4), r.collided_with)
        out.append(EpisodeRecord(spec.label, *dataclasses.astuple(cond), ep, seed, *fields))
    return out


def run_grid(
    controllers: Sequence[ControllerSpec],
    conditions: Sequence[Condition],
    episodes: int,
    base_seed: int = 0,
    workers: int | None = 1,
    overrides: dict[str, Any] | None = None,
    progress: bool = False,
    backend: Backend = LOCAL,
) -> list[EpisodeRecord]:
    """Run every controller ``episodes`` times in every condition; the records in grid order.

    ``workers == 1`` runs in this process; more start "spawn" processes, and a Ray ``backend``
    sends the jobs to Ray workers (:func:`psto_mj.evaluation.parallel.map_jobs`). The order of
    the result never depends on which worker finished first, nor does any record.
    """
    from tqdm import tqdm

    from psto_mj.policies.heuristics import is_heuristic

    ov = json.dumps(overrides or {}, sort_keys=True)
    # Condition-major, so that the controllers of a condition reuse a worker's environment.
    jobs = [
        _Job(c, cond, tuple(range(i, min(i + CHUNK, episodes))), base_seed, ov)
        for cond in conditions
        for c in controllers
        for i in range(0, episodes, CHUNK)
    ]
    total = episodes * len(conditions) * len(controllers)
    bar = tqdm(total=total, unit="ep", disable=not progress, smoothing=0.05, file=sys.stderr)
    # Heuristics never touch torch: importing it would only slow every worker's start.
    learned = any(not is_heuristic(c.source) for c in controllers)
    init = single_threaded_torch if learned else None
    records: list[EpisodeRecord] = []
    try:
        # As they finish, so that the bar moves; the records are sorted below.
        for out in map_jobs(_run_job, jobs, workers, initializer=init, ordered=False, backend=backend):
            records += out
            bar.update(len(out))
    finally:
        bar.close()
        # Jobs run in this process (one worker or one job) filled its caches: a caller here
        # should not keep those environments alive.
        _ENVS.clear()
        _CONTROLLERS.clear()
    order = {c.label: i for i, c in enumerate(controllers)}
    cond_order = {c: i for i, c in enumerate(conditions)}
    records.sort(key=lambda r: (order[r.controller], cond_order[r.condition], r.episode))
    return records


def summarize(
    controllers: Sequence[ControllerSpec], conditions: Sequence[Condition], records: Sequence[EpisodeRecord]
) -> Metrics:
    """Metrics per (controller label, condition), in controller then grid order."""
    groups: dict[tuple[str, Condition], list[EpisodeRecord]] = {
        (c.label, cond): [] for c in controllers for cond in conditions
    }
    for r in records:
        groups[(r.controller, r.condition)].append(r)
    return {k: aggregate(v) for k, v in groups.items()}
