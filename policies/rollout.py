"""Run whole episodes of a pursuit environment with a controller (render, evaluate, record)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import dm_env
import numpy as np
from dm_control import composer

from psto_mj.policies.base import Controller


@dataclass
class EpisodeResult:
    """How one episode went."""

    outcome: str
    steps: int
    """Policy steps until the end (the capture time when ``outcome == "capture"``)."""
    episode_return: float
    seed: int | None = None
    collided_with: list[str] = field(default_factory=list)
    reward_terms: dict[str, float] = field(default_factory=dict)
    """Sums of the unweighted dense reward terms over the episode."""

    @property
    def captured(self) -> bool:
        return self.outcome == "capture"


StepCallback = Callable[[composer.Environment, dm_env.TimeStep, np.ndarray | None], None]


def reseed(env: composer.Environment, seed: int) -> None:
    """Make the next ``env.reset()`` start the episode that ``seed`` defines, whatever ran before."""
    env.random_state.seed(int(seed) % 2**32)


def run_episode(
    env: composer.Environment,
    controller: Controller,
    seed: int | None = None,
    callback: StepCallback | None = None,
) -> EpisodeResult:
    """Reset (reseeded with ``seed`` if given) and run until the episode ends.

    ``callback(env, timestep, action)`` is called after the reset (action None) and after
    every step, e.g. to render frames or record logs.
    """
    if seed is not None:
        reseed(env, seed)
    ts = env.reset()
    controller.reset(env.task.config)
    if callback is not None:
        callback(env, ts, None)
    total = 0.0
    while not ts.last():
        action = controller.act(ts.observation)
        ts = env.step(action)
        total += float(ts.reward or 0.0)
        if callback is not None:
            callback(env, ts, action)
    task = env.task
    terms = {k.removeprefix("reward/"): v for k, v in task.episode_terms.items()}
    return EpisodeResult(task.outcome, task.step_count, total, seed, list(task.collided_with), terms)
