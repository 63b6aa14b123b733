"""The PSTO actor: a dual-stream CNN over the PSTO, proprioception, an MLP and a Beta head.

LiDAR stream (channel 0, dense): two 3x3 convolutions with max pooling, circular padding in
azimuth (column 0 and column 119 are neighbours). Intent stream (channel 1, sparse): a strided
convolution first (the full-resolution dilated stack is memory-bound on a CPU), then a dilated
convolution that widens the azimuth receptive field to ~40 degrees, squeeze-and-excitation
channel attention, and max pooling (sparse peaks survive max pooling, not average pooling).
Both streams end at 16 x 3 x 10; with the 12-d proprioception that is a 972-wide MLP input.

Why these sizes: on this project's 2-core CPU, PPO's update pass costs about 1,000 samples/s
with a 3,400-wide latent and 2,000-3,000 with ~500-1,000 (measured, see BENCHMARKS.md), and the
pursuit needs bearing more than fine range detail: 3 x 10 cells of 36 degrees keep where the
evader, teammates and obstacles are, while the convolutions before the pooling keep where
inside a cell.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict import TensorDict

from psto_mj.policies.compat import library_mismatch

try:
    from rsl_rl.models import CNNModel
except ImportError as _err:  # rsl-rl before 5 had no models package
    raise library_mismatch("rsl-rl-lib", _err) from _err


class _CircularConv(nn.Module):
    """Conv2d with circular padding along azimuth (width) and zero padding along elevation."""

    def __init__(self, cin: int, cout: int, kernel: tuple[int, int], stride=(1, 1), dilation=(1, 1)) -> None:
        super().__init__()
        self.pad_w = dilation[1] * (kernel[1] - 1) // 2
        self.pad_h = dilation[0] * (kernel[0] - 1) // 2
        self.conv = nn.Conv2d(cin, cout, kernel, stride=stride, dilation=dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.cat([x[..., -self.pad_w :], x, x[..., : self.pad_w]], dim=-1) if self.pad_w else x
        x = F.pad(x, (0, 0, self.pad_h, self.pad_h))
        return self.conv(x)


class _SqueezeExcite(nn.Module):
    """Channel attention of Hu et al. (CVPR 2018)."""

    def __init__(self, channels: int, reduction: int = 4) -> None:
        super().__init__()
        self.fc1 = nn.Linear(channels, max(channels // reduction, 1))
        self.fc2 = nn.Linear(max(channels // reduction, 1), channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = torch.sigmoid(self.fc2(F.elu(self.fc1(x.mean(dim=(2, 3))))))
        return x * w[:, :, None, None]


def lidar_stream(c1: int, c2: int) -> nn.Sequential:
    """The LiDAR stream: (B, 1, rows, cols) depth -> (B, c2, rows / 2, cols / 12)."""
    return nn.Sequential(
        _CircularConv(1, c1, (3, 3)),
        nn.ELU(),
        nn.MaxPool2d((2, 2), ceil_mode=True),
        _CircularConv(c1, c2, (3, 3)),
        nn.ELU(),
        nn.MaxPool2d((1, 6), ceil_mode=True),
    )


def stream_cells(rows: int, cols: int) -> int:
    """Cells of each stream's output grid: (rows / 2) x (cols / 12), rounded up."""
    return math.ceil(rows / 2) * math.ceil(math.ceil(cols / 2) / 6)


class DualStreamEncoder(nn.Module):
    """(B, 2, rows, cols) PSTO -> (B, output_dim) latent.

    Args:
        rows, cols: PSTO grid (6 x 120).
        channels: channels of the two convolutions of each stream.
        r_max: LiDAR range; channel 0 is scaled to [0, 1] by it.
        intent_scale: channel 1 is divided by this (the evader strength V_evader).
    """

    output_channels = None  # flattened output (rsl-rl's CNNModel checks this)

    def __init__(
        self,
        rows: int = 6,
        cols: int = 120,
        channels: tuple[int, int] = (8, 16),
        r_max: float = 10.0,
        intent_scale: float = 2.0,
    ) -> None:
        super().__init__()
        c1, c2 = channels
        self.r_max, self.intent_scale = float(r_max), float(intent_scale)
        self.lidar = lidar_stream(c1, c2)
        self.intent = nn.Sequential(
            _CircularConv(1, c1, (3, 5), stride=(1, 2)),
            nn.ELU(),
            _CircularConv(c1, c2, (3, 3), dilation=(1, 3)),
            nn.ELU(),
            _SqueezeExcite(c2),
        )
        # Both streams pool to the same grid: (rows / 2, cols / 12) cells.
        self.intent_pool = nn.MaxPool2d((2, 6), ceil_mode=True)
        self.output_dim = 2 * c2 * stream_cells(rows, cols)

    def forward(self, psto: torch.Tensor) -> torch.Tensor:
        lidar = self.lidar(psto[:, :1] / self.r_max)
        intent = self.intent_pool(self.intent(psto[:, 1:2] / self.intent_scale))
        return torch.cat([lidar.flatten(1), intent.flatten(1)], dim=-1)


class PSTOActor(CNNModel):
    """rsl-rl actor model: :class:`DualStreamEncoder` on ``psto``, concatenated with ``proprio``.

    Takes rsl-rl's model arguments plus ``encoder`` (keyword arguments of the encoder). A
    subclass swaps the grid's encoder (``encoder_class``, built with the grid's rows and cols)
    and, with ``network_cfg``, the MLP after it.
    """

    encoder_class: type[nn.Module] = DualStreamEncoder

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        activation: str = "elu",
        obs_normalization: bool = False,
        distribution_cfg: dict | None = None,
        encoder: dict | None = None,
        network_cfg: dict | None = None,
        **_: object,
    ) -> None:
        psto = obs["psto"]
        enc = self.encoder_class(rows=psto.shape[2], cols=psto.shape[3], **(encoder or {}))
        # Keywords, not positions: rsl-rl 6 inserted ``network_cfg`` before ``distribution_cfg``.
        super().__init__(
            obs,
            obs_groups,
            obs_set,
            output_dim,
            hidden_dims=hidden_dims,
            activation=activation,
            obs_normalization=obs_normalization,
            network_cfg=network_cfg,
            distribution_cfg=distribution_cfg,
            cnns={"psto": enc},
        )


def actor_obs_example(rows: int = 6, cols: int = 120, batch: int = 1) -> TensorDict:
    """Zero observations with the actor's groups and shapes (to build a model outside training)."""
    return TensorDict(
        {"psto": torch.zeros(batch, 2, rows, cols), "proprio": torch.zeros(batch, 12)}, batch_size=[batch]
    )
