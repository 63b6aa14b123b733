"""Warm start for PPO: behaviour cloning of a heuristic pursuer into the PSTO actor.

On a CPU, PPO from a random actor spends its first millions of samples learning to fly
towards the evader at all. Cloning a heuristic first (the actor sees only its own PSTO and
proprioception, the heuristic's action is the label) gives PPO a policy that already chases,
and a critic fitted to the heuristic's returns; PPO then improves on it. The actor's Beta head
is fitted on its mean (squared error, in speed-limit units) with its concentration held near
``kappa`` (alpha + beta), so PPO starts with room to explore. With DAgger rounds
(``TrainConfig.bc_dagger``) the clone then flies episodes of its own, the heuristic labels every
state it visits (``collect(..., labeler=...)``), and the clone is refitted on all of them: a clone
of the heuristic's own episodes never sees the states its own errors lead to.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from psto_mj.evaluation.parallel import EnvCache, map_jobs, single_threaded_torch
from psto_mj.policies.base import Controller
from psto_mj.tasks.config import MAX_PURSUERS
from psto_mj.training.curriculum import Stage

_ENVS = EnvCache(size=MAX_PURSUERS)
"""This process's environments, one per team size (episode conditions change without a rebuild)."""


@dataclass
class Demonstrations:
    """Per-row samples: observations as the actor and critic see them, the action, the return."""

    psto: np.ndarray
    proprio: np.ndarray
    critic: np.ndarray
    intent: np.ndarray
    action: np.ndarray
    returns: np.ndarray
    outcomes: list[str]

    def __len__(self) -> int:
        return len(self.action)


ROWS = ("psto", "proprio", "critic", "intent", "action", "returns")
"""The per-row fields of :class:`Demonstrations`."""


class _Labelled(Controller):
    """Flies ``actor`` and keeps what ``labeler`` would have done in the same observation (DAgger)."""

    def __init__(self, actor: Controller, labeler: Controller) -> None:
        self.actor, self.labeler = actor, labeler
        self.label = np.zeros((0, 2))

    def reset(self, config: Any) -> None:
        super().reset(config)
        self.actor.reset(config)
        self.labeler.reset(config)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.label = self.labeler.act(obs)
        return self.actor.act(obs)


def _collect_episode(args: tuple) -> dict[str, Any]:
    controller, stage, overrides, seed, gamma, labeler = args
    from psto_mj.control.controllers import clip_speed
    from psto_mj.policies import make_controller
    from psto_mj.policies.rollout import run_episode
    from psto_mj.tasks import make_env

    env = _ENVS.get(stage.team_size, lambda: make_env(num_pursuers=stage.team_size, seed=seed, **overrides))
    env.task.configure_episodes(**stage.sample(np.random.default_rng(seed)))
    ctl = make_controller(controller)
    if labeler:
        ctl = _Labelled(ctl, make_controller(labeler))
    rows: dict[str, list] = {
        "psto": [],
        "proprio": [],
        "critic": [],
        "intent": [],
        "action": [],
        "reward": [],
    }
    last_obs: list = [None]

    def on_step(e, ts, action) -> None:
        if action is not None:  # the previous observation and the action taken in it
            o = last_obs[0]
            rows["psto"].append(o["psto"].astype(np.float16))
            rows["proprio"].append(o["proprio"])
            rows["critic"].append(o["global_state"])
            rows["intent"].append(o["intent"])
            label = ctl.label if labeler else action
            rows["action"].append(clip_speed(label, e.task.config.pursuer_max_speed).astype(np.float32))
            rows["reward"].append(float(ts.reward))
        last_obs[0] = ts.observation

    result = run_episode(env, ctl, seed=seed, callback=on_step)
    rewards = np.array(rows.pop("reward"))
    ret = np.zeros_like(rewards)
    acc = 0.0
    for k in range(len(rewards) - 1, -1, -1):
        acc = rewards[k] + gamma * acc
        ret[k] = acc
    out = {k: np.concatenate(v) for k, v in rows.items()}
    out["returns"] = np.repeat(ret.astype(np.float32), stage.team_size)
    out["outcome"] = result.outcome
    return out


def collect(
    controller: str | Sequence[str],
    stages: list[Stage],
    episodes: int,
    overrides: dict[str, Any],
    workers: int,
    seed: int,
    gamma: float,
    progress: bool = True,
    labeler: str | Sequence[str] = "",
) -> Demonstrations:
    """Run ``episodes`` episodes of ``controller`` (a heuristic's name or a policy file), cycling
    through ``stages``, in ``workers`` processes (0 or 1: in this one); episode ``i`` has the seed
    ``seed * 100_003 + i`` wherever it runs. The actions are the controller's own, or with
    ``labeler`` what that controller would have done in each visited state (DAgger); the returns
    are always those of the episodes flown. ``controller`` and ``labeler`` may each be one spec per
    stage instead of one for all."""
    from tqdm import tqdm

    def per_stage(spec: str | Sequence[str]) -> list[str]:
        specs = [spec] * len(stages) if isinstance(spec, str) else list(spec)
        if len(specs) != len(stages):
            raise ValueError(f"{len(specs)} demonstrator specs for {len(stages)} stages")
        return specs

    fliers, labelers = per_stage(controller), per_stage(labeler)  # resolved once, not per episode
    n = len(stages)
    jobs = [
        (fliers[i % n], stages[i % n], overrides, seed * 100_003 + i, gamma, labelers[i % n])
        for i in range(episodes)
    ]
    # In this process, torch keeps the learner's thread count.
    init = single_threaded_torch if workers > 1 else None
    try:
        results = map_jobs(_collect_episode, jobs, workers, initializer=init)
        parts = list(tqdm(results, total=len(jobs), desc="demos", disable=not progress))
    finally:
        _ENVS.clear()  # environments built in this process are not needed after the warm start
    return merge([Demonstrations(**{k: p[k] for k in ROWS}, outcomes=[p["outcome"]]) for p in parts])


def merge(parts: list[Demonstrations]) -> Demonstrations:
    """One set of demonstrations from several (an episode's each, or DAgger's rounds)."""
    cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ROWS}
    return Demonstrations(**cat, outcomes=[o for p in parts for o in p.outcomes])


ROWS_FILE = "demonstrations.npz"
"""Where a run with ``TrainConfig.bc_keep_rows`` writes its warm start's rows."""


def save_rows(demos: Demonstrations, path: Path) -> None:
    """Write every row (and the episodes' outcomes) to ``path``, atomically: a crash mid-write
    never leaves a partial file for a later run's ``bc_rows`` to read."""
    tmp = path.with_name(path.name + ".tmp.npz")
    arrays = {k: getattr(demos, k) for k in ROWS}
    np.savez(tmp, outcomes=np.array(demos.outcomes, dtype=str), **arrays)
    tmp.replace(path)


def load_rows(path: Path, widths: dict[str, tuple[int, ...]]) -> Demonstrations:
    """Rows :func:`save_rows` wrote, checked against the shape of each row the task makes now
    (``widths``: field -> per-row shape); any other file is refused with what is wrong."""
    if not path.is_file():
        raise FileNotFoundError(f"demonstrations file {path} does not exist (a run's {ROWS_FILE})")
    fields = None
    try:
        data = np.load(path, allow_pickle=False)
        if isinstance(data, np.lib.npyio.NpzFile):  # not a single .npy array
            with data:
                fields = {k: data[k] for k in data.files}
    except (OSError, ValueError):  # not an archive, or one holding Python objects
        pass
    if fields is None:
        raise ValueError(f"demonstrations file {path} is not a {ROWS_FILE} written by a run")
    missing = [k for k in (*ROWS, "outcomes") if k not in fields]
    if missing:
        raise ValueError(f"demonstrations file {path} lacks {', '.join(missing)}; write it with bc_keep_rows")
    n = len(fields["action"])
    for key, shape in {**widths, "action": (2,), "returns": ()}.items():
        got = fields[key].shape
        if got != (n, *shape):
            raise ValueError(
                f"demonstrations file {path}: {key} rows have shape {got[1:]} for {got[0]} rows, "
                f"the task makes {shape} for each of {n} (another PSTO or task configuration?)"
            )
    outcomes = [str(o) for o in fields.pop("outcomes")]
    return Demonstrations(**{k: fields[k] for k in ROWS}, outcomes=outcomes)


def clone(
    alg,
    demos: Demonstrations,
    epochs: int,
    batch: int = 256,
    lr: float = 1e-3,
    kappa: float = 8.0,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, float]:
    """Fit rsl-rl's actor (mean action) and, for PPO, its critic (returns) to the demonstrations.

    A Beta head (PPO) is also held near concentration ``kappa``; a squashed Gaussian's spread
    (SAC) is left to SAC's temperature, and SAC's Q critics are not fitted: the returns of the
    demonstrations value states, not actions.
    """
    from rsl_rl.modules.distribution import BetaDistribution
    from tensordict import TensorDict
    from tqdm import tqdm

    actor, critic = alg.actor, getattr(alg, "critic", None)
    beta = isinstance(actor.distribution, BetaDistribution)
    v_max = float(actor.distribution.range_scale.max()) if not beta else actor.distribution.action_range[1]
    params = list(actor.parameters()) + ([] if critic is None else list(critic.parameters()))
    opt = torch.optim.Adam(params, lr=lr)
    n = len(demos)
    gen = torch.Generator().manual_seed(seed)
    psto = torch.from_numpy(demos.psto)
    proprio, crit = torch.from_numpy(demos.proprio), torch.from_numpy(demos.critic)
    intent = torch.from_numpy(demos.intent)
    target, returns = torch.from_numpy(demos.action), torch.from_numpy(demos.returns)
    if critic is not None:
        critic.update_normalization(TensorDict({"critic": crit}, batch_size=[n]))
    zero = torch.zeros(())
    stats: dict[str, float] = {}
    for epoch in tqdm(range(epochs), desc="clone", disable=not progress):
        perm = torch.randperm(n, generator=gen)
        totals = np.zeros(3)
        for start in range(0, max(n - batch, 0) + 1, batch):  # fewer rows than a batch: one batch
            idx = perm[start : start + batch]
            obs = TensorDict(
                {
                    "psto": psto[idx].float(),
                    "proprio": proprio[idx],
                    "critic": crit[idx],
                    "intent": intent[idx],
                },
                batch_size=[len(idx)],
            )
            actor(obs, stochastic_output=True)  # updates the distribution's parameters
            mean = actor.output_mean
            action_loss = ((mean - target[idx]) / v_max).pow(2).mean()
            kappa_loss = zero
            if beta:
                a, b = actor.output_distribution_params
                kappa_loss = (torch.log(a + b) - np.log(kappa)).pow(2).mean()
            value_loss = zero if critic is None else (critic(obs).squeeze(-1) - returns[idx]).pow(2).mean()
            loss = action_loss + 0.1 * kappa_loss + 0.01 * value_loss
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            totals += (action_loss.item(), kappa_loss.item(), value_loss.item())
        steps = max(1, n // batch)
        stats = {
            "epoch": epoch,
            "action_mse": totals[0] / steps,
            "kappa": totals[1] / steps,
            "value": totals[2] / steps,
        }
    return stats
