"""Train the LSTM evader predictor on simulated evader trajectories and report its accuracy.

    python -m psto_mj.predictor_train --out psto_mj/data/evader_lstm.npz
        [--episodes N] [--seed S] [--epochs E]   (defaults: 400 episodes, seed 0, 300 epochs)

Steps (deterministic for a given ``--seed``):

1. Data: episodes of the real pursuit task (LiDAR off, which only the pursuers' obstacle
   avoidance uses) with heuristic teams (``janosov``, ``apf``, ``angelani``, some pursuers
   random-walking) or all-random-walk teams, evader speeds uniform in 0.8-2.0 m/s, 2-4
   pursuers, 0-9 obstacles; the evader's true xy is recorded at the policy rate (10 Hz).
2. Training: windows of these tracks, rotated and mirrored about the arena centre (the arena is
   circular, so both are symmetries of the task). Half of the batches follow the effective-
   position process of eq. 4: in occlusion segments the input is first a constant-velocity
   coast (the Kalman track, valid for up to 1 s) and then the model's own previous first
   waypoint, so the model learns from the inputs it will really get.
3. Evaluation: held-out episodes (other seeds) at 0.8, 1.0, 1.2, 1.4, 1.6 and 2.0 m/s; ADE and
   FDE of the LSTM (numpy inference of the saved weights, as deployed) against constant-velocity
   extrapolation; a markdown report is printed and saved next to the weights.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from psto_mj.evaluation.rollout import run_episode
from psto_mj.geometry import yaw_from_quat
from psto_mj.perception.predictor import (
    FORMAT_VERSION,
    N_FEATURES,
    ConstantVelocityPredictor,
    LSTMPredictor,
    lstm_decode,
    lstm_features,
)
from psto_mj.policies import make_controller
from psto_mj.policies.base import Controller
from psto_mj.tasks import make_env
from psto_mj.tasks.config import TaskConfig

EVAL_SPEEDS = (0.8, 1.0, 1.2, 1.4, 1.6, 2.0)
TEAMS = ("janosov", "apf", "angelani", "random")
EVAL_SEED_OFFSET = 1_000_003
"""Held-out episodes use seeds from ``seed + EVAL_SEED_OFFSET`` on: no overlap with training."""
DISP_SCALE = 0.2
"""Displacement unit, m: one step of the fastest evader (2 m/s x 0.1 s), so inputs are O(1)."""


# --------------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Simulated trajectories
# --------------------------------------------------------------------------------------------


class MixedTeam(Controller):
    """A heuristic team in which some pursuers random-walk instead (all of them without a base).

    Walkers hold a random world-frame direction and speed for 1-3 s and turn back inwards near
    the wall; they make the evader wander, slip and flee in situations the heuristics avoid.
    """

    name = "mixed"

    def __init__(self, base: Controller | None, walkers: np.ndarray, rng: np.random.Generator) -> None:
        self.base, self.walkers, self.rng = base, np.asarray(walkers, dtype=bool), rng

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        if self.base is not None:
            self.base.reset(config)
        n = config.num_pursuers
        self._dir = np.zeros((n, 2))
        self._left = np.zeros(n)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        cfg = self.config
        out = np.zeros((cfg.num_pursuers, 2)) if self.base is None else np.array(self.base.act(obs))
        own = np.asarray(obs["teammate_est"])
        yaw = yaw_from_quat(np.asarray(obs["proprio"])[:, :4])
        for i in np.flatnonzero(self.walkers):
            pos = own[i, i, :2]
            self._left[i] -= cfg.control_dt
            near_wall = np.linalg.norm(pos) > cfg.arena.radius - 1.5
            if self._left[i] <= 0 or (near_wall and np.dot(self._dir[i], pos) > 0):
                ang = (
                    math.atan2(-pos[1], -pos[0]) + self.rng.uniform(-1.0, 1.0)
                    if near_wall
                    else self.rng.uniform(-math.pi, math.pi)
                )
                speed = self.rng.uniform(0.3, 1.0) * cfg.pursuer_max_speed
                self._dir[i] = speed * np.array([math.cos(ang), math.sin(ang)])
                self._left[i] = self.rng.uniform(1.0, 3.0)
            c, s = math.cos(yaw[i]), math.sin(yaw[i])
            v = self._dir[i]
            out[i] = (c * v[0] + s * v[1], -s * v[0] + c * v[1])  # world -> heading frame
        return out


@dataclass
class Track:
    """One episode's evader track at the policy rate."""

    xy: np.ndarray
    """(T, 2) true planar positions, m."""
    vel: np.ndarray
    """(T, 2) true planar velocities, m/s."""
    z: float
    speed: float
    team: str
    seed: int


def episode_spec(seed: int, speed: float | None = None) -> dict:
    """Team size, obstacles, speed, team kind and walkers of the episode ``seed`` (reproducible)."""
    rng = np.random.default_rng([seed, 7])
    n = int(rng.integers(2, 5))
    spec = {
        "num_pursuers": n,
        "num_obstacles": int(rng.integers(0, 10)),
        "evader_speed": float(rng.uniform(0.8, 2.0)) if speed is None else float(speed),
        "team": TEAMS[int(rng.integers(len(TEAMS)))],
    }
    walkers = np.ones(n, dtype=bool) if spec["team"] == "random" else np.zeros(n, dtype=bool)
    if spec["team"] != "random" and rng.random() < 0.3:
        walkers[rng.choice(n, size=int(rng.integers(1, n)), replace=False)] = True
    spec["walkers"] = walkers
    return spec


def simulate_track(seed: int, speed: float | None = None, episode_steps: int | None = None) -> Track:
    """Run the episode ``seed`` and record the evader (``speed`` fixes the evader speed)."""
    spec = episode_spec(seed, speed)
    overrides: dict = {"lidar.enabled": False}
    if episode_steps is not None:
        overrides["episode_steps"] = int(episode_steps)
    env = make_env(spec["num_pursuers"], spec["num_obstacles"], spec["evader_speed"], seed=seed, **overrides)
    team = spec["team"]
    base = None if team == "random" else make_controller(team)
    ctrl = (
        base if not spec["walkers"].any() else MixedTeam(base, spec["walkers"], np.random.default_rng(seed))
    )
    xs: list[np.ndarray] = []
    vs: list[np.ndarray] = []

    def record(env, ts, action) -> None:
        st = env.task.state
        xs.append(st["pos"][-1].copy())
        vs.append(st["vel"][-1, :2].copy())

    run_episode(env, ctrl, seed=seed, callback=record)
    pos = np.array(xs)
    return Track(pos[:, :2], np.array(vs), float(pos[0, 2]), spec["evader_speed"], team, seed)


def simulate_tracks(
    seeds: list[int], speeds: list[float | None], desc: str, episode_steps: int | None = None
) -> list[Track]:
    """Tracks of several episodes, with a progress bar."""
    return [
        simulate_track(s, v, episode_steps)
        for s, v in tqdm(list(zip(seeds, speeds)), desc=desc, unit="ep", leave=False)
    ]


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


@dataclass
class TrainConfig:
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


def occlusion_masks(batch: int, window: int, cfg: TrainConfig, rng: np.random.Generator) -> np.ndarray:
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


def train(
    tracks: list[Track], cfg: TrainConfig, horizon: int, radius: float, seed: int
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
            losses.append(float(loss))
            bar.update()
        history.append(float(np.mean(losses)))
        bar.set_postfix(loss=f"{history[-1]:.4f}")
    bar.close()
    return model, history


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------


def _errors(pred: np.ndarray, xy: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-step ADE and FDE (m) of predictions (T, H, 2) at steps 1..T-1-H (full horizon known)."""
    t = np.arange(1, len(xy) - horizon)
    fut = xy[t[:, None] + np.arange(1, horizon + 1)[None]]
    d = np.linalg.norm(pred[t] - fut, axis=-1)
    return d.mean(axis=1), d[:, -1]


def evaluate_track(
    track: Track, predictor: LSTMPredictor, occ: np.ndarray, dt: float
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """ADE/FDE per step of each method on one track.

    Clean: every step observed. Occluded (``*_occ``): ``occ`` (P, T) gives P occlusion patterns,
    run as P agents through eq. 4 exactly as the pipeline does (an occluded step's effective
    position is the previous prediction's first waypoint); only occluded steps are scored.
    """
    xy, hk, n = track.xy, predictor.horizon, len(track.xy)
    pos3 = np.column_stack([xy, np.full(n, track.z)])
    steps = np.arange(1, hk + 1)[None, :, None]
    last = np.vstack([np.zeros((1, 2)), np.diff(xy, axis=0)])
    out = {
        "lstm": _errors(predictor.run(pos3)[:, :, :2], xy, hk),
        "cv_last2": _errors(xy[:, None] + steps * last[:, None], xy, hk),
        "cv_vel": _errors(xy[:, None] + steps * dt * track.vel[:, None], xy, hk),
    }
    m = occ.shape[0]
    # CV's velocity, while observed: the true one, or the last two positions when both were seen.
    vel_true = np.column_stack([track.vel, np.zeros(n)])
    vel_last2 = np.column_stack([last / dt, np.zeros(n)])
    runs = {
        "lstm_occ": (predictor, None),
        "cv_vel_occ": (ConstantVelocityPredictor(hk, dt), vel_true),
        "cv_last2_occ": (ConstantVelocityPredictor(hk, dt), vel_last2),
    }
    for key, (model, vel) in runs.items():
        model.reset(m)
        pred = np.zeros((m, n, hk, 2))
        prev = None
        for t in range(n):
            seen = ~occ[:, t]
            p = np.repeat(pos3[t : t + 1], m, axis=0)
            if prev is not None:
                p[~seen] = prev[~seen, 0]
            v_ok = seen & (~occ[:, t - 1] if t > 0 else False) if key == "cv_last2_occ" else seen
            v = np.zeros((m, 3)) if vel is None else np.repeat(vel[t : t + 1], m, axis=0)
            prev = model.step(p, v, v_ok)
            pred[:, t] = prev[:, :, :2]
        scored = [_errors(pred[j], xy, hk) for j in range(m)]
        keep = [occ[j, 1 : n - hk] for j in range(m)]
        out[key] = (
            np.concatenate([a[k] for (a, _), k in zip(scored, keep)]),
            np.concatenate([f[k] for (_, f), k in zip(scored, keep)]),
        )
    return out


def eval_occlusion(patterns: int, length: int, rng: np.random.Generator) -> np.ndarray:
    """(patterns, length) occlusion masks of an evaluation track: segments of 5-20 steps
    (0.5-2 s) starting with probability 3 % per step; the first step is observed."""
    occ = np.zeros((patterns, length), dtype=bool)
    for j, t in zip(*np.nonzero(rng.random((patterns, length)) < 0.03)):
        if t > 0:
            occ[j, t : t + rng.integers(5, 21)] = True
    return occ


def evaluate(
    tracks: list[Track], predictor: LSTMPredictor, dt: float, seed: int, patterns: int = 4
) -> dict[float, dict[str, tuple[float, float, int]]]:
    """Per evader speed and method: mean ADE, mean FDE and the number of scored steps."""
    rng = np.random.default_rng([seed, 13])
    by_speed: dict[float, dict[str, tuple[list, list]]] = {}
    for tr in tracks:
        res = evaluate_track(tr, predictor, eval_occlusion(patterns, len(tr.xy), rng), dt)
        acc = by_speed.setdefault(round(tr.speed, 3), {})
        for key, (ade, fde) in res.items():
            acc.setdefault(key, ([], []))
            acc[key][0].append(ade)
            acc[key][1].append(fde)
    table: dict[float, dict[str, tuple[float, float, int]]] = {}
    for speed in sorted(by_speed):
        row = {}
        for key, (ades, fdes) in by_speed[speed].items():
            a, f = np.concatenate(ades), np.concatenate(fdes)
            row[key] = (
                float(a.mean()) if len(a) else math.nan,
                float(f.mean()) if len(f) else math.nan,
                len(a),
            )
        table[speed] = row
    return table


def step_cost_us(predictor: LSTMPredictor, agents: int = 4, calls: int = 2000) -> float:
    """Median wall time of one :meth:`LSTMPredictor.step` for ``agents`` agents, microseconds."""
    predictor.reset(agents)
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-3, 3, (agents, 2)), np.ones(agents)])
    vel, valid = np.zeros((agents, 3)), np.ones(agents, dtype=bool)
    times = []
    for _ in range(calls):
        p[:, :2] += rng.normal(0, 0.1, (agents, 2))
        t0 = time.perf_counter()
        predictor.step(p, vel, valid)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def report_markdown(table: dict[float, dict], header: list[str]) -> str:
    """The accuracy report as markdown."""
    lines = [*header, ""]
    lines += [
        "Clean histories (every step observed), all steps with the full 1 s horizon ahead:",
        "",
        "| speed (m/s) | samples | LSTM ADE | LSTM FDE | CV last-2 ADE | CV last-2 FDE "
        "| CV true-vel ADE | CV true-vel FDE | LSTM / best CV ADE |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for speed, row in table.items():
        la, lf, n = row["lstm"]
        ca, cf, _ = row["cv_last2"]
        va, vf, _ = row["cv_vel"]
        lines.append(
            f"| {speed:.1f} | {n} | {la:.3f} | {lf:.3f} | {ca:.3f} | {cf:.3f} | {va:.3f} | {vf:.3f} "
            f"| {la / min(ca, va):.2f} |"
        )
    lines += [
        "",
        "Occluded steps under eq. 4 (the previous prediction's first waypoint is the effective position;"
        " CV holds its last velocity), occlusions of 0.5-2 s starting at 3 % per step, 4 patterns per"
        " track:",
        "",
        "| speed (m/s) | occluded samples | LSTM ADE | LSTM FDE | CV last-2 ADE | CV last-2 FDE "
        "| CV true-vel ADE | CV true-vel FDE |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for speed, row in table.items():
        la, lf, n = row["lstm_occ"]
        ca, cf, _ = row["cv_last2_occ"]
        va, vf, _ = row["cv_vel_occ"]
        lines.append(
            f"| {speed:.1f} | {n} | {la:.3f} | {lf:.3f} | {ca:.3f} | {cf:.3f} | {va:.3f} | {vf:.3f} |"
        )
    lines.append("")
    lines.append(
        "ADE: mean Euclidean error over the 10 waypoints (m); FDE: error of the last one (1 s ahead)."
    )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.predictor_train",
        description="Simulate evader trajectories, train the LSTM evader predictor, write its weights "
        "and an accuracy report (<out stem>_report.md) next to them.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("psto_mj/data/evader_lstm.npz"), help="weight file")
    parser.add_argument("--episodes", type=int, default=400, help="training episodes")
    parser.add_argument("--eval-episodes", type=int, default=8, help="held-out episodes per evaluated speed")
    parser.add_argument("--seed", type=int, default=0, help="seeds data, augmentation and initialisation")
    parser.add_argument(
        "--epochs", type=int, default=TrainConfig.epochs, help="passes over the training steps"
    )
    parser.add_argument("--hidden", type=int, default=TrainConfig.hidden, help="LSTM hidden size")
    parser.add_argument(
        "--horizon", type=int, default=None, help="waypoints (default: TaskConfig's PSTO horizon)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps runs reproducible)")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    task = TaskConfig()
    horizon = args.horizon or task.psto.horizon
    dt, radius = task.control_dt, task.arena.radius
    cfg = TrainConfig(epochs=args.epochs, hidden=args.hidden)
    t0 = time.perf_counter()

    train_seeds = [args.seed * 100_003 + i for i in range(args.episodes)]
    tracks = simulate_tracks(train_seeds, [None] * len(train_seeds), "train episodes")
    eval_seeds, eval_speeds = [], []
    for j, v in enumerate(EVAL_SPEEDS):
        for i in range(args.eval_episodes):
            eval_seeds.append(args.seed * 100_003 + EVAL_SEED_OFFSET + j * 1000 + i)
            eval_speeds.append(v)
    held_out = simulate_tracks(eval_seeds, eval_speeds, "held-out episodes")
    t_sim = time.perf_counter() - t0
    steps = sum(len(t.xy) for t in tracks)
    print(
        f"simulated {len(tracks)} training tracks ({steps} steps) and {len(held_out)} held-out "
        f"in {t_sim:.0f} s"
    )

    model, history = train(tracks, cfg, horizon, radius, args.seed)
    t_train = time.perf_counter() - t0 - t_sim
    meta = {
        "dt": dt,
        "disp_scale": DISP_SCALE,
        "arena_radius": radius,
        "seed": args.seed,
        "episodes": args.episodes,
        "epochs": args.epochs,
        "train_steps": steps,
        "final_loss_m": history[-1],
    }
    model.save_npz(args.out, meta)

    predictor = LSTMPredictor(horizon, dt, args.out)
    table = evaluate(held_out, predictor, dt, args.seed)
    cost = step_cost_us(predictor)
    header = [
        "# Evader LSTM predictor: accuracy on held-out simulated episodes",
        "",
        f"Command: `python -m psto_mj.predictor_train --out {args.out} --episodes {args.episodes} "
        f"--seed {args.seed} --epochs {args.epochs}`  ",
        f"Training: {len(tracks)} episodes, {steps} steps at 10 Hz, speeds 0.8-2.0 m/s, 2-4 pursuers "
        f"(janosov / apf / angelani / random walk), 0-9 obstacles; LSTM hidden {cfg.hidden}, "
        f"{args.epochs} epochs, final training loss {history[-1]:.4f} m.  ",
        f"Held-out: {args.eval_episodes} episodes per speed (seeds disjoint from training).  ",
        f"Time: simulation {t_sim:.0f} s, training {t_train:.0f} s.  ",
        f"Inference: {cost:.1f} us per step for 4 agents (numpy, median).  ",
        "CV last-2: velocity from the last two positions; CV true-vel: the simulator's true velocity.",
    ]
    text = report_markdown(table, header)
    report = args.out.with_name(args.out.stem + "_report.md")
    report.write_text(text)
    print(text)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes) and {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
