"""Shared helpers for the controller tests: an episode's closest approach, a PSTO observation."""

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


def _psto_observation(seed: int, n: int = 3) -> dict[str, np.ndarray]:
    """A PSTO policy's observation for ``n`` pursuers: sparse LiDAR depths, an evader's peak in
    each intent row, random proprioception with a unit quaternion."""
    rng = np.random.default_rng(seed)
    psto = np.zeros((n, 2, 6, 120), np.float32)
    psto[:, 0] = rng.uniform(0, 10, (n, 6, 120)) * (rng.random((n, 6, 120)) < 0.2)
    psto[:, 1, 1, rng.integers(0, 120, n)] = 1.5
    proprio = rng.normal(size=(n, 12)).astype(np.float32)
    proprio[:, :4] /= np.linalg.norm(proprio[:, :4], axis=1, keepdims=True)
    return {"psto": psto, "proprio": proprio}


@pytest.fixture
def psto_observation() -> Callable[..., dict[str, np.ndarray]]:
    return _psto_observation
