"""The paper's learned baselines: Purely Reactive, Velocity-Aware, Separated-Input and OPEN.

Every baseline reads observation groups training hands every actor (``psto``, ``proprio``, the
privileged ``critic`` = ``global_state``, and ``intent``: the PSTO's predicted evader and
teammate trajectories as a flat vector) and keeps only what the baseline's definition gives it.
The two MLP baselines read ``psto``, ``proprio`` and ``critic``:

- **reactive** (intent-blind): a sparse ring of range readings from the pursuer's own LiDAR
  (:data:`RING_SECTORS` sectors of 15 degrees, each the nearest return in the PSTO's LiDAR
  channel: :class:`SparseRing`), its proprioception, and the instantaneous positions of the
  evader and the teammates relative to it, plus its own position in the arena. No velocities of
  anyone else, no predicted motion, no obstacle states.
- **velocity** (vector intent + MLP): the reactive inputs plus the ground-truth velocities of the
  evader and the teammates and its own, the ideal stand-in for a learned predictor.

The intent channel of the PSTO and the obstacle slots of ``global_state`` reach the network
but are never read (:class:`FieldSelectNetwork` picks its inputs by index), which the tests
check by perturbing them. The model is the PSTO actor's (rsl-rl's ``CNNModel``) with the parameter-free ring
as its "CNN" for ``psto``, so it trains, distils and exports to ONNX like the PSTO actor.

- **separated** (vector intent + CNN): the PSTO actor's LiDAR stream on the PSTO's depth channel
  alone (:class:`LidarEncoder`), with the same predicted trajectories the intent channel projects
  handed over as the ``intent`` vector, concatenated after the convolutions with proprioception:
  the same information as the PSTO, without its spatial alignment.
- **open** (the SOTA on privileged states): one layer of multi-head self-attention
  (:class:`AttentionNetwork`) over entity tokens built from ground-truth ``global_state`` (itself,
  the evader, the teammates and the obstacle boxes) and the evader's predicted trajectory (the
  LSTM's, from ``intent``); no LiDAR.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from rsl_rl.modules import MLP
from tensordict import TensorDict

from psto_mj.policies.actor import PSTOActor, lidar_stream, stream_cells
from psto_mj.policies.teacher import HeadNetwork, entities
from psto_mj.tasks.config import MAX_PURSUERS
from psto_mj.tasks.kernels import GLOBAL_STATE_DIM, GLOBAL_STATE_SLICES
from psto_mj.tasks.perception import INTENT_SLOTS

RING_SECTORS = 24
"""Sectors of the sparse ring (15 degrees each): the small range scan of a reactive MARL policy."""
PROPRIO_DIM = 12

_S = GLOBAL_STATE_SLICES
_MATE = _S["teammates"].start


def _mate_fields(offsets: tuple[int, ...]) -> list[int]:
    """``global_state`` indices of the given offsets in every teammate slot (5 wide)."""
    return [_MATE + 5 * k + o for k in range(MAX_PURSUERS - 1) for o in offsets]


STATE_FIELDS: dict[str, list[int]] = {
    # Own position, evader position, teammate positions and masks, wall distance.
    "reactive": [4, 5, 8, 9, *_mate_fields((0, 1, 4)), _S["scalars"].start],
    # ... plus own, evader and teammate velocities (ground truth).
    "velocity": [4, 5, 6, 7, 8, 9, 10, 11, *_mate_fields((0, 1, 2, 3, 4)), _S["scalars"].start],
}
"""Which ``global_state`` columns each baseline reads (see :data:`GLOBAL_STATE_SLICES`)."""


class SparseRing(nn.Module):
    """(B, 2, rows, cols) PSTO -> (B, RING_SECTORS): the nearest LiDAR return per sector over all
    elevation rows, as the PSTO's proximity ``r_max - range`` in units of ``r_max`` (0: nothing
    within range, 1: touching). Parameter-free."""

    output_channels = None  # flattened output (rsl-rl's CNNModel checks this)

    def __init__(
        self, rows: int = 6, cols: int = 120, r_max: float = 10.0, sectors: int = RING_SECTORS
    ) -> None:
        super().__init__()
        if cols % sectors:
            raise ValueError(f"the PSTO's {cols} columns do not split into {sectors} sectors")
        # A fixed window (rows x sector width): ONNX needs the pooling kernel to be static.
        self.window, self.r_max, self.output_dim = (rows, cols // sectors), float(r_max), sectors

    def forward(self, psto: torch.Tensor) -> torch.Tensor:
        proximity = psto[:, :1] / self.r_max  # (B, 1, rows, cols); the intent channel is not read
        return F.max_pool2d(proximity, self.window).flatten(1)


class FieldSelectNetwork(nn.Module):
    """rsl-rl network on the model's latent [proprio, global_state, ring] that reads only
    ``fields`` of ``global_state`` (with all of proprio and the ring) into an MLP."""

    def __init__(
        self,
        input_dim: int,
        output_dim: int | list[int],
        kind: str = "reactive",
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        activation: str = "elu",
    ) -> None:
        super().__init__()
        if input_dim != PROPRIO_DIM + GLOBAL_STATE_DIM + RING_SECTORS:
            raise ValueError(
                f"FieldSelectNetwork reads proprio, global_state and the ring "
                f"({PROPRIO_DIM + GLOBAL_STATE_DIM + RING_SECTORS} wide), got {input_dim}"
            )
        if kind not in STATE_FIELDS:
            raise ValueError(f"unknown baseline kind {kind!r}; known: {', '.join(STATE_FIELDS)}")
        state = [PROPRIO_DIM + i for i in STATE_FIELDS[kind]]
        ring = range(PROPRIO_DIM + GLOBAL_STATE_DIM, input_dim)
        self.register_buffer("index", torch.tensor([*range(PROPRIO_DIM), *state, *ring]), persistent=False)
        self.mlp = MLP(len(self.index), output_dim, list(hidden_dims), activation)

    @property
    def output_layer(self) -> nn.Linear:
        return self.mlp.output_layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x.index_select(-1, self.index))


class BaselineActor(PSTOActor):
    """rsl-rl actor model of an MLP baseline ``kind`` (``reactive`` or ``velocity``) on ``psto``,
    ``proprio`` and ``critic``: the ring for the grid, :class:`FieldSelectNetwork` after it."""

    encoder_class = SparseRing

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        kind: str = "reactive",
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        activation: str = "elu",
        r_max: float = 10.0,
        **kwargs: object,
    ) -> None:
        network = {
            "class_name": "psto_mj.policies.baselines:FieldSelectNetwork",
            "kind": kind,
            "hidden_dims": list(hidden_dims),
            "activation": activation,
        }
        kwargs.update(hidden_dims=hidden_dims, activation=activation, encoder={"r_max": r_max})
        super().__init__(obs, obs_groups, obs_set, output_dim, network_cfg=network, **kwargs)


class LidarEncoder(nn.Module):
    """(B, 2, rows, cols) PSTO -> the PSTO actor's LiDAR-stream features of channel 0 only."""

    output_channels = None

    def __init__(
        self, rows: int = 6, cols: int = 120, channels: tuple[int, int] = (8, 16), r_max: float = 10.0
    ) -> None:
        super().__init__()
        self.r_max = float(r_max)
        self.lidar = lidar_stream(*channels)
        self.output_dim = channels[1] * stream_cells(rows, cols)

    def forward(self, psto: torch.Tensor) -> torch.Tensor:
        return self.lidar(psto[:, :1] / self.r_max).flatten(1)


class SeparatedActor(PSTOActor):
    """rsl-rl actor model of the Separated-Input ablation on ``psto``, ``proprio`` and ``intent``:
    the PSTO actor with :class:`LidarEncoder` for its dual-stream encoder."""

    encoder_class = LidarEncoder


def _tracks(intent: torch.Tensor) -> torch.Tensor:
    """The ``intent`` vector (B, D) as (B, 1 + INTENT_SLOTS, 2 (K+1) + 1) tracks (evader first)."""
    return intent.reshape(intent.shape[0], 1 + INTENT_SLOTS, -1)


class AttentionNetwork(HeadNetwork):
    """OPEN's network: [global_state, intent] (B, GLOBAL_STATE_DIM + D) -> rsl-rl output.

    Tokens: the agent (own position and velocity, wall distance), the evader (relative position
    and velocity, its predicted trajectory and whether there is one), each teammate (relative
    position and velocity) and each obstacle (relative position and distance), each kind through
    its own embedding; absent teammates and obstacles are masked out of the attention. The head
    reads the agent's token after one residual self-attention layer, a masked mean of all
    tokens, and the agent's and the evader's raw state.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int | list[int],
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        entity_dim: int = 64,
        heads: int = 4,
        activation: str = "elu",
    ) -> None:
        super().__init__()
        track = (input_dim - GLOBAL_STATE_DIM) // (1 + INTENT_SLOTS)
        if input_dim <= GLOBAL_STATE_DIM or (input_dim - GLOBAL_STATE_DIM) % (1 + INTENT_SLOTS):
            raise ValueError(
                f"AttentionNetwork reads global_state ({GLOBAL_STATE_DIM}) and an intent vector of "
                f"{1 + INTENT_SLOTS} tracks, got width {input_dim}"
            )
        if entity_dim % heads:
            raise ValueError(f"entity_dim {entity_dim} must be a multiple of heads {heads}")

        def embed(width: int) -> MLP:
            return MLP(width, entity_dim, [entity_dim], activation, last_activation=activation)

        self.ego, self.evader = embed(5), embed(4 + track)
        self.mates, self.obstacles = embed(4), embed(3)
        self.attention = nn.MultiheadAttention(entity_dim, heads, batch_first=True)
        self.head = MLP(2 * entity_dim + 8, output_dim, list(hidden_dims), activation)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        s = GLOBAL_STATE_SLICES
        state, intent = x[:, :GLOBAL_STATE_DIM], x[:, GLOBAL_STATE_DIM:]
        e = entities(state)
        wall = state[:, s["scalars"].start : s["scalars"].start + 1]
        tokens = torch.cat(
            [
                self.ego(torch.cat([e["own"], wall], dim=-1)).unsqueeze(1),
                self.evader(torch.cat([e["evader"], _tracks(intent)[:, 0]], dim=-1)).unsqueeze(1),
                self.mates(e["mates"]),
                self.obstacles(e["obstacles"]),
            ],
            dim=1,
        )
        always = torch.ones_like(e["mates_mask"][:, :2])  # the agent and the evader
        present = torch.cat([always, e["mates_mask"], e["obstacles_mask"]], dim=1) > 0.5
        mixed, _ = self.attention(tokens, tokens, tokens, key_padding_mask=~present, need_weights=False)
        tokens = tokens + mixed
        weights = present.unsqueeze(-1).to(tokens.dtype)
        pooled = (tokens * weights).sum(dim=1) / weights.sum(dim=1)
        return torch.cat([tokens[:, 0], pooled, e["own"], e["evader"]], dim=-1)
