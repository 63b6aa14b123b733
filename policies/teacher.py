"""The privileged-state teacher: a permutation-invariant network on the task's ``global_state``.

``global_state`` (:mod:`psto_mj.tasks.kernels`) gives every pursuer its own position and
velocity, the evader relative to it, up to three teammates and nine obstacles in padded, masked
slots, and a few scalars, all true states. :class:`EntitySetNetwork` reads those slots as two
sets: each teammate and each obstacle goes through a small shared MLP, and masked max and mean
pooling over the set make the result independent of slot order and of how many slots are filled,
so one network serves teams of 2, 3 and 4 and any obstacle count. The agent's one-hot index is
not read (teammates are interchangeable). The pooled features, the agent's own and the evader's
state go through an MLP head whose last layer is rsl-rl's output layer, so rsl-rl's ``MLPModel``
uses this as its ``network_cfg`` with any output distribution (here the Beta head of the PSTO
actor) and exports it to ONNX like its own MLP.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.modules import MLP

from psto_mj.tasks.config import MAX_OBSTACLES, MAX_PURSUERS
from psto_mj.tasks.kernels import GLOBAL_STATE_DIM, GLOBAL_STATE_SLICES

TEAMMATE_FEATURES = 5
"""Per teammate slot: relative position (2), velocity (2), mask."""
OBSTACLE_FEATURES = 3
"""Per obstacle slot: relative position (2), mask."""


def _masked_pool(features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, S, E) features of S slots, (B, S) mask -> (B, 2E) masked max and mean (0 if empty)."""
    m = mask.unsqueeze(-1)
    count = m.sum(dim=1)
    mean = (features * m).sum(dim=1) / count.clamp(min=1.0)
    peak = torch.where(m > 0, features, torch.full_like(features, -1e9)).amax(dim=1)
    peak = torch.where(count > 0, peak, torch.zeros_like(peak))
    return torch.cat([peak, mean], dim=-1)


class EntitySetNetwork(nn.Module):
    """``global_state`` (B, GLOBAL_STATE_DIM) -> rsl-rl output (B, *output_dim).

    Args:
        input_dim: must be ``GLOBAL_STATE_DIM`` (rsl-rl passes the observation width).
        output_dim: what the output distribution needs (``[2, 2]`` for the Beta head).
        hidden_dims: the head MLP's hidden layers.
        entity_dim: width of each teammate's and obstacle's embedding.
        activation: rsl-rl activation name.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int | list[int],
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        entity_dim: int = 64,
        activation: str = "elu",
    ) -> None:
        super().__init__()
        if input_dim != GLOBAL_STATE_DIM:
            raise ValueError(
                f"EntitySetNetwork reads global_state ({GLOBAL_STATE_DIM} wide), got {input_dim}"
            )
        self.mates = MLP(
            TEAMMATE_FEATURES - 1, entity_dim, [entity_dim], activation, last_activation=activation
        )
        self.obstacles = MLP(
            OBSTACLE_FEATURES, entity_dim, [entity_dim], activation, last_activation=activation
        )
        s = GLOBAL_STATE_SLICES
        own = s["own"].stop - s["own"].start + s["evader"].stop - s["evader"].start
        scalars = s["scalars"].stop - s["scalars"].start
        self.head = MLP(own + scalars + 1 + 4 * entity_dim, output_dim, list(hidden_dims), activation)

    @property
    def output_layer(self) -> nn.Linear:
        """The last linear layer (rsl-rl's distributions initialise it)."""
        return self.head.output_layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = GLOBAL_STATE_SLICES
        batch = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        mates = x[:, s["teammates"]].reshape(-1, MAX_PURSUERS - 1, TEAMMATE_FEATURES)
        obstacles = x[:, s["obstacles"]].reshape(-1, MAX_OBSTACLES, OBSTACLE_FEATURES)
        rel = obstacles[..., :2]
        # The obstacle's distance as a feature of its own: what the repulsion of a heuristic reads.
        obstacle_in = torch.cat([rel, rel.norm(dim=-1, keepdim=True)], dim=-1)
        evader = x[:, s["evader"]]
        parts = [
            x[:, s["own"]],
            evader,
            evader[:, :2].norm(dim=-1, keepdim=True),
            x[:, s["scalars"]],
            _masked_pool(self.mates(mates[..., :4]), mates[..., 4]),
            _masked_pool(self.obstacles(obstacle_in), obstacles[..., 2]),
        ]
        out = self.head(torch.cat(parts, dim=-1))
        return out.reshape(*batch, *out.shape[1:])
