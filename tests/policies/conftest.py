"""Shared episode helper for the controller tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from psto_mj.policies.base import Controller
from psto_mj.tasks import make_env


def _closest_approach(
    controller: Controller, steps: int = 80, speed: float = 0.3, seed: int = 3
) -> tuple[float, float, str]:
    """Fly a 2-vs-1 episode with 3 obstacles; (initial, closest pursuer-evader distance, outcome)."""
    env = make_env(2, 3, speed, seed=seed)
    controller.reset(env.task.config)
    ts = env.reset()

    def nearest() -> float:
        pos = env.task.state.pos
        return float(np.linalg.norm(pos[:2, :2] - pos[2, :2], axis=1).min())

    d0 = closest = nearest()
    for _ in range(steps):
        ts = env.step(controller.act(ts.observation))
        closest = min(closest, nearest())
        if ts.last():
            break
    return d0, closest, env.task.outcome


@pytest.fixture
def closest_approach() -> Callable[..., tuple[float, float, str]]:
    return _closest_approach
