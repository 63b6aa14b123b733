"""The paper's MLP baselines: the Purely Reactive and the Velocity-Aware actor.

Both read the same three observation groups as training hands every actor (``psto``,
``proprio`` and the privileged ``critic`` = ``global_state``) and keep only what the baseline's
definition gives it:

- **reactive** (intent-blind): a sparse ring of range readings from the pursuer's own LiDAR
  (:data:`RING_SECTORS` sectors of 15 degrees, each the nearest return in the PSTO's LiDAR
  channel: :class:`SparseRing`), its proprioception, and the instantaneous positions of the
  evader and the teammates relative to it, plus its own position in the arena. No velocities of
  anyone else, no predicted motion, no obstacle states.
- **velocity** (vector intent + MLP): the reactive inputs plus the ground-truth velocities of the
  evader and the teammates and its own, the ideal stand-in for a learned predictor.

The intent channel of the PSTO and the obstacle slots of ``global_state`` reach the network
but are never read (:class:`FieldSelectNetwork` picks its inputs by index), which the tests
check by perturbing them. The model is rsl-rl's ``CNNModel`` with the parameter-free ring as
its "CNN" for ``psto``, so it trains, distils and exports to ONNX like the PSTO actor.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from rsl_rl.models import CNNModel
from rsl_rl.modules import MLP
from tensordict import TensorDict

from psto_mj.tasks.config import MAX_PURSUERS
from psto_mj.tasks.kernels import GLOBAL_STATE_DIM, GLOBAL_STATE_SLICES

RING_SECTORS = 24
"""Sectors of the sparse ring (15 degrees each): the small range scan of a reactive MARL policy."""
PROPRIO_DIM = 12
BASELINE_KINDS = ("reactive", "velocity")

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


class BaselineActor(CNNModel):
    """rsl-rl actor model of a baseline ``kind`` (``reactive`` or ``velocity``) on ``psto``,
    ``proprio`` and ``critic``; takes rsl-rl's model arguments."""

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        kind: str = "reactive",
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        activation: str = "elu",
        obs_normalization: bool = False,
        distribution_cfg: dict | None = None,
        r_max: float = 10.0,
        **_: object,
    ) -> None:
        network = {
            "class_name": "psto_mj.policies.baselines:FieldSelectNetwork",
            "kind": kind,
            "hidden_dims": list(hidden_dims),
            "activation": activation,
        }
        super().__init__(
            obs,
            obs_groups,
            obs_set,
            output_dim,
            hidden_dims=hidden_dims,
            activation=activation,
            obs_normalization=obs_normalization,
            network_cfg=network,
            distribution_cfg=distribution_cfg,
            cnns={"psto": SparseRing(obs["psto"].shape[2], obs["psto"].shape[3], r_max)},
        )
