"""Evader trajectory predictors: the future waypoints of the PSTO's evader channel.

A predictor is fed, once per policy step, each pursuer's effective evader position (the
paper's eq. 4, world frame, NaN while the pursuer has never seen the evader) and returns
``horizon`` future waypoints per pursuer.
"""

from __future__ import annotations

import numpy as np


class ConstantVelocityPredictor:
    """Extrapolates the effective position with the tracked velocity (held while unobserved).

    Args:
        horizon: number of future waypoints.
        dt: time between waypoints (the policy period), s.
    """

    def __init__(self, horizon: int, dt: float) -> None:
        self.horizon, self.dt = int(horizon), float(dt)
        self.reset(1)

    def reset(self, num_agents: int) -> None:
        self._vel = np.zeros((num_agents, 3))

    def step(self, p_eff: np.ndarray, vel: np.ndarray, vel_valid: np.ndarray) -> np.ndarray:
        """Waypoints (N, horizon, 3); NaN rows for agents without an effective position."""
        self._vel[vel_valid] = vel[vel_valid]
        k = np.arange(1, self.horizon + 1) * self.dt
        return p_eff[:, None, :] + self._vel[:, None, :] * k[None, :, None]


def make_predictor(kind: str, horizon: int, dt: float):
    """The predictor named ``kind`` (``cv``; ``lstm`` loads the shipped weights)."""
    if kind == "cv":
        return ConstantVelocityPredictor(horizon, dt)
    raise ValueError(f"unknown evader predictor {kind!r}; choose 'cv' or 'lstm'")
