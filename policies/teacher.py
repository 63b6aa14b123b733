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

import numpy as np
import torch
import torch.nn as nn
from rsl_rl.modules import MLP

from psto_mj.policies.base import Controller
from psto_mj.tasks.config import MAX_OBSTACLES, MAX_PURSUERS, TaskConfig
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


def entities(state: torch.Tensor) -> dict[str, torch.Tensor]:
    """The entities of ``global_state`` rows (B, GLOBAL_STATE_DIM): ``own`` and ``evader`` (B, 4),
    ``mates`` (B, 3, 4: relative position, velocity) with ``mates_mask`` (B, 3), ``obstacles``
    (B, 9, 3: relative position and distance) with ``obstacles_mask`` (B, 9)."""
    s = GLOBAL_STATE_SLICES
    mates = state[:, s["teammates"]].reshape(-1, MAX_PURSUERS - 1, TEAMMATE_FEATURES)
    obstacles = state[:, s["obstacles"]].reshape(-1, MAX_OBSTACLES, OBSTACLE_FEATURES)
    rel = obstacles[..., :2]
    return {
        "own": state[:, s["own"]],
        "evader": state[:, s["evader"]],
        "mates": mates[..., :4],
        "mates_mask": mates[..., 4],
        # The obstacle's distance as a feature of its own: what the repulsion of a heuristic reads.
        "obstacles": torch.cat([rel, rel.norm(dim=-1, keepdim=True)], dim=-1),
        "obstacles_mask": obstacles[..., 2],
    }


class HeadNetwork(nn.Module):
    """An rsl-rl network whose last stage is the MLP ``self.head`` on ``self.features(x)`` of
    (B, D) rows; any leading batch shape is flattened around it."""

    head: MLP

    @property
    def output_layer(self) -> nn.Linear:
        """The last linear layer (rsl-rl's distributions initialise it)."""
        return self.head.output_layer

    def features(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch = x.shape[:-1]
        out = self.head(self.features(x.reshape(-1, x.shape[-1])))
        return out.reshape(*batch, *out.shape[1:])


class EntitySetNetwork(HeadNetwork):
    """``global_state`` (B, GLOBAL_STATE_DIM) -> rsl-rl output (B, *output_dim).

    Args:
        input_dim: must be ``GLOBAL_STATE_DIM`` (rsl-rl passes the observation width).
        output_dim: what the output distribution needs (``[2, 2]`` for the Beta head).
        hidden_dims: the head MLP's hidden layers.
        entity_dim: width of each teammate's and obstacle's embedding.
        activation: rsl-rl activation name.
        proximity: length scale (arena radii) of the contact features; 0 for none. With it, each
            teammate and obstacle also carries exp(-distance / proximity), and the head reads
            the wall's exp(-clearance / proximity) and that times its outward normal. Positions
            in arena radii put the last half metre before a wall within 0.06 of zero, where an
            unnormalised MLP hardly tells contact from safety; these features span (0, 1] there.
            They come last in every input, so :func:`widen_inputs` carries a network trained
            without them over unchanged.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int | list[int],
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        entity_dim: int = 64,
        activation: str = "elu",
        proximity: float = 0.0,
    ) -> None:
        super().__init__()
        if not proximity >= 0.0:
            raise ValueError(f"EntitySetNetwork: proximity must be >= 0 (arena radii), got {proximity}")
        self.proximity = float(proximity)
        extra = 1 if proximity > 0 else 0
        if input_dim != GLOBAL_STATE_DIM:
            raise ValueError(
                f"EntitySetNetwork reads global_state ({GLOBAL_STATE_DIM} wide), got {input_dim}"
            )
        self.mates = MLP(
            TEAMMATE_FEATURES - 1 + extra, entity_dim, [entity_dim], activation, last_activation=activation
        )
        self.obstacles = MLP(
            OBSTACLE_FEATURES + extra, entity_dim, [entity_dim], activation, last_activation=activation
        )
        s = GLOBAL_STATE_SLICES
        own = s["own"].stop - s["own"].start + s["evader"].stop - s["evader"].start
        scalars = s["scalars"].stop - s["scalars"].start
        head_in = own + scalars + 1 + 4 * entity_dim + 3 * extra
        self.head = MLP(head_in, output_dim, list(hidden_dims), activation)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        e = entities(x)
        mates, obstacles = e["mates"], e["obstacles"]
        scalars = x[:, GLOBAL_STATE_SLICES["scalars"]]
        near: list[torch.Tensor] = []
        if self.proximity > 0:
            mates = torch.cat([mates, self._near(mates[..., :2].norm(dim=-1, keepdim=True))], dim=-1)
            obstacles = torch.cat([obstacles, self._near(obstacles[..., 2:3])], dim=-1)
            wall = self._near(scalars[:, :1])  # scalars[0]: the wall's clearance
            own = e["own"][:, :2]
            normal = own / own.norm(dim=-1, keepdim=True).clamp(min=1e-6)
            near = [wall, wall * normal]
        parts = [
            e["own"],
            e["evader"],
            e["evader"][:, :2].norm(dim=-1, keepdim=True),
            scalars,
            _masked_pool(self.mates(mates), e["mates_mask"]),
            _masked_pool(self.obstacles(obstacles), e["obstacles_mask"]),
            *near,
        ]
        return torch.cat(parts, dim=-1)

    def _near(self, distance: torch.Tensor) -> torch.Tensor:
        return torch.exp(-distance.clamp(min=0.0) / self.proximity)


def onboard_state(
    global_state: np.ndarray,
    teammate_est: np.ndarray,
    evader_est: np.ndarray,
    held: np.ndarray,
    scale: float,
) -> np.ndarray:
    """``global_state`` rows (N, D) with what each pursuer knows in place of the truth.

    Own position and velocity, the evader and the teammates come from the pursuer's own estimates
    (``teammate_est`` (N, N, 6), row i column i being its own state; ``evader_est`` (N, 7) with
    a valid flag), the way its student observation builds them. ``held`` (N, 6) keeps each
    pursuer's last valid evader estimate and is updated in place: while the evader is neither
    seen nor heard of, the pursuer acts on where it was last known (zeros, i.e. "here", before
    it ever was). A teammate without an estimate leaves its slot masked. Obstacles, the wall and
    the scalars stay as they are: the student's LiDAR sees the obstacles near it.
    """
    out = np.array(global_state, dtype=np.float32, copy=True)
    n = out.shape[0]
    s = GLOBAL_STATE_SLICES
    own = np.asarray(teammate_est, dtype=np.float64)[np.arange(n), np.arange(n)]
    own = np.where(np.isfinite(own), own, 0.0)
    out[:, s["own"]] = np.hstack([own[:, :2] / scale, own[:, 3:5]])
    ev = np.asarray(evader_est, dtype=np.float64)
    fresh = (ev[:, 6] > 0.5) & np.isfinite(ev[:, :6]).all(axis=1)
    held[fresh] = ev[fresh, :6]
    known = np.isfinite(held).all(axis=1)
    rel = np.where(known[:, None], (held[:, :2] - own[:, :2]) / scale, 0.0)
    vel = np.where(known[:, None], held[:, 3:5], 0.0)
    out[:, s["evader"]] = np.hstack([rel, vel])
    mates = out[:, s["teammates"]].reshape(n, MAX_PURSUERS - 1, TEAMMATE_FEATURES)
    mates[:] = 0.0
    for i in range(n):
        k = 0
        for j in range(n):
            if j == i:
                continue
            mate = np.asarray(teammate_est[i, j], dtype=np.float64)
            if np.isfinite(mate).all():
                rel = (mate[:2] - own[i, :2]) / scale
                mates[i, k] = (rel[0], rel[1], mate[3], mate[4], 1.0)
            k += 1
    out[:, s["teammates"]] = mates.reshape(n, -1)
    return out


class OnboardTeacher(Controller):
    """A teacher policy acting on :func:`onboard_state`: the privileged network, but fed the
    evader and teammates as the pursuers know them (radio link, Kalman filters, line of sight).

    What it loses against the teacher on exact states is the part of the student-teacher gap
    that the evader's and teammates' information explains.
    """

    def __init__(self, policy: Controller) -> None:
        self.policy = policy
        self.name = f"{policy.name}-onboard"
        self.task_overrides = dict(policy.task_overrides)
        self._held = np.full((0, 6), np.nan)

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        self.policy.reset(config)
        self._held = np.full((config.num_pursuers, 6), np.nan)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        state = onboard_state(
            obs["global_state"], obs["teammate_est"], obs["evader_est"], self._held, self.config.arena.radius
        )
        return self.policy.act_state(state)
