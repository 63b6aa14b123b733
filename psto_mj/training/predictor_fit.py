"""The evader predictor's network and its fitting to simulated tracks.

Training takes windows of the tracks, rotated and mirrored about the arena centre (the arena is
circular, so both are symmetries of the task). A share of the batches follow the effective-
position process of eq. 4: in occlusion segments the input is first a constant-velocity coast
(the Kalman track, valid for up to 1 s) and then the model's own previous first waypoint, so the
model learns from the inputs it will really get. Deterministic for a given seed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from psto_mj.perception.predictor import FORMAT_VERSION, N_FEATURES, lstm_decode, lstm_features
from psto_mj.training.predictor_data import Track

DISP_SCALE = 0.2
"""Displacement unit, m: one step of the fastest evader (2 m/s x 0.1 s), so inputs are O(1)."""


class EvaderLSTM(nn.Module):
    """The predictor network: one LSTM layer over per-step features, an MLP head giving
    ``horizon`` planar displacements (as a correction to constant velocity, see
    :func:`psto_mj.perception.predictor.lstm_decode`).
    :class:`psto_mj.perception.predictor.LSTMPredictor` runs these
    weights with numpy."""

    def __init__(self, hidden: int = 64, horizon: int = 10, head_hidden: int = 64) -> None:
        super().__init__()
        self.hidden, self.horizon = hidden, horizon
        self.lstm = nn.LSTM(N_FEATURES, hidden, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(hidden, head_hidden), nn.Tanh(), nn.Linear(head_hidden, 2 * horizon)
        )
        # Start at constant velocity: the correction head begins near zero.
        with torch.no_grad():
            self.head[2].weight.mul_(0.1)
            self.head[2].bias.zero_()

    def forward(
        self, features: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Head output (B, T, 2H) and the final (h, c) for features (B, T, N_FEATURES)."""
        h, state = self.lstm(features, state)
        return self.head(h), state

    def predict(self, xy: torch.Tensor, disp_scale: float, radius: float) -> torch.Tensor:
        """Future displacements (B, T, H, 2), m, along clean tracks xy (B, T, 2) from a fresh state."""
        disp = torch.cat([torch.zeros_like(xy[:, :1]), xy[:, 1:] - xy[:, :-1]], dim=1)
        y, _ = self(lstm_features(disp, xy, disp_scale, radius, torch.cat))
        steps = torch.arange(1, self.horizon + 1, dtype=xy.dtype)[:, None]
        return lstm_decode(y, disp, steps, disp_scale)

    def save_npz(self, path: Path, meta: dict) -> None:
        """Write the weights (float32, ``state_dict`` names) and metadata for the numpy predictor."""
        arrays = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in self.state_dict().items()}
        full = {"format": FORMAT_VERSION, "hidden": self.hidden, "horizon": self.horizon, **meta}
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:  # a file object, so numpy does not append ".npz" to the name
            np.savez_compressed(f, meta=np.array(json.dumps(full)), **arrays)

    @classmethod
    def from_npz(cls, path: str | Path) -> EvaderLSTM:
        """The torch module of a weight file (for tests and fine-tuning)."""
        from psto_mj.perception.predictor import load_weights

        arrays, meta = load_weights(path)
        model = cls(int(meta["hidden"]), int(meta["horizon"]), int(arrays["head.0.weight"].shape[0]))
        model.load_state_dict({k: torch.from_numpy(v.astype(np.float32)) for k, v in arrays.items()})
        return model


@dataclass
class FitConfig:
    """Training hyper-parameters (defaults fit the ~15 min budget on 1-2 CPU cores)."""

    epochs: int = 300
    batch: int = 128
    window: int = 64
    hidden: int = 64
    lr: float = 3e-3
    occluded_fraction: float = 0.5
    """Share of batches trained on the eq. 4 occlusion process."""
    occlusion_rate: float = 0.04
    """Per-step probability that an occlusion segment starts (in occluded batches)."""
    occlusion_len: tuple[int, int] = (2, 30)
    max_coast: int = 10
    """Occlusion segments start with up to this many steps of constant-velocity coasting (the
    Kalman track stays valid for ``TrackerConfig.max_age`` = 1 s)."""


class WindowSampler:
    """Random windows (B, window + horizon, 2) of the training tracks, augmented."""

    def __init__(self, tracks: list[Track], window: int, horizon: int, rng: np.random.Generator) -> None:
        tracks = [t for t in tracks if len(t.xy) >= 2]
        self.lengths = np.array([len(t.xy) for t in tracks])
        self.offsets = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])
        self.xy = np.concatenate([t.xy for t in tracks])
        self.window, self.horizon, self.rng = window, horizon, rng
        self.steps = int(self.lengths.sum())
        # Every step is equally likely to start a window.
        self._p = (self.lengths - 1) / (self.lengths - 1).sum()

    def sample(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (B, W + H, 2), the last one repeated past the end, and their validity."""
        rng = self.rng
        tr = rng.choice(len(self.lengths), size=batch, p=self._p)
        start = (rng.random(batch) * (self.lengths[tr] - 1)).astype(np.int64)
        j = start[:, None] + np.arange(self.window + self.horizon)[None]
        valid = j < self.lengths[tr, None]
        xy = self.xy[self.offsets[tr, None] + np.minimum(j, self.lengths[tr, None] - 1)]
        ang = rng.uniform(-math.pi, math.pi, batch)
        c, s = np.cos(ang), np.sin(ang)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (B, 2, 2)
        rot[rng.random(batch) < 0.5, :, 1] *= -1  # mirror y before rotating
        return np.einsum("bij,btj->bti", rot, xy), valid


def occlusion_masks(batch: int, window: int, cfg: FitConfig, rng: np.random.Generator) -> np.ndarray:
    """(B, W) bool, True where the evader is unobserved; the first step is always observed."""
    occ = np.zeros((batch, window), dtype=bool)
    starts = rng.random((batch, window)) < cfg.occlusion_rate
    starts[:, 0] = False
    for b, t in zip(*np.nonzero(starts)):
        occ[b, t : t + rng.integers(cfg.occlusion_len[0], cfg.occlusion_len[1] + 1)] = True
    return occ


def masked_distance(err: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean error (m) over the valid entries: the ADE the report measures."""
    d = torch.sqrt((err**2).sum(-1) + 1e-6)
    return (d * mask).sum() / mask.sum().clamp(min=1.0)


def future_targets(xy: torch.Tensor, valid: torch.Tensor, window: int, horizon: int) -> tuple:
    """True positions (B, W, H, 2) k = 1..H steps after each window step, and their mask."""
    fut = torch.stack([xy[:, k : k + window] for k in range(1, horizon + 1)], dim=2)
    m = torch.stack([valid[:, k : k + window] for k in range(1, horizon + 1)], dim=2)
    return fut, m & valid[:, :window, None]


def closed_loop(
    model: EvaderLSTM,
    xy: torch.Tensor,
    occ: torch.Tensor,
    coast: torch.Tensor,
    disp_scale: float,
    radius: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Effective positions (B, W, 2) and predicted displacements (B, W, H, 2) under eq. 4.

    Observed steps take the true position; an occluded step takes, for its first ``coast`` steps,
    the constant-velocity coast of the last observed displacement, then the previous
    prediction's first waypoint. Gradients flow through the fed-back predictions.
    """
    b, w = occ.shape
    steps = torch.arange(1, model.horizon + 1, dtype=xy.dtype)[:, None]
    state = None
    p_prev = xy[:, 0]
    first = torch.zeros_like(p_prev)
    v_obs = torch.zeros_like(p_prev)
    age = torch.zeros(b, dtype=torch.long)
    effs, preds = [], []
    for t in range(w):
        if t == 0:
            p, disp = xy[:, 0], torch.zeros_like(p_prev)
        else:
            age = torch.where(occ[:, t], age + 1, torch.zeros_like(age))
            coasting = (age <= coast)[:, None]
            fill = torch.where(coasting, p_prev + v_obs, p_prev + first)
            p = torch.where(occ[:, t, None], fill, xy[:, t])
            disp = p - p_prev
            v_obs = torch.where(occ[:, t, None], v_obs, disp)
        y, state = model(lstm_features(disp, p, disp_scale, radius, torch.cat)[:, None], state)
        pred = lstm_decode(y[:, 0], disp, steps, disp_scale)
        effs.append(p)
        preds.append(pred)
        p_prev, first = p, pred[:, 0]
    return torch.stack(effs, 1), torch.stack(preds, 1)


def fit(
    tracks: list[Track], cfg: FitConfig, horizon: int, radius: float, seed: int
) -> tuple[EvaderLSTM, list[float]]:
    """Fit an :class:`EvaderLSTM`; returns it and the mean loss (m) of each epoch."""
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 11])
    sampler = WindowSampler(tracks, cfg.window, horizon, rng)
    model = EvaderLSTM(cfg.hidden, horizon)
    per_epoch = max(1, math.ceil(sampler.steps / cfg.window / cfg.batch))
    total = cfg.epochs * per_epoch
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=total, pct_start=0.05)
    history: list[float] = []
    bar = tqdm(total=total, desc="train", unit="batch", leave=False)
    for _ in range(cfg.epochs):
        losses = []
        for _ in range(per_epoch):
            xy_np, valid_np = sampler.sample(cfg.batch)
            xy = torch.from_numpy(xy_np).float()
            valid = torch.from_numpy(valid_np)
            fut, mask = future_targets(xy, valid, cfg.window, horizon)
            if rng.random() < cfg.occluded_fraction:
                occ = torch.from_numpy(occlusion_masks(cfg.batch, cfg.window, cfg, rng))
                coast = torch.from_numpy(rng.integers(0, cfg.max_coast + 1, cfg.batch))
                eff, pred = closed_loop(model, xy[:, : cfg.window], occ, coast, DISP_SCALE, radius)
            else:
                eff = xy[:, : cfg.window]
                pred = model.predict(eff, DISP_SCALE, radius)
            loss = masked_distance(eff[:, :, None] + pred - fut, mask.float())
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            bar.update()
        history.append(float(np.mean(losses)))
        bar.set_postfix(loss=f"{history[-1]:.4f}")
    bar.close()
    return model, history
