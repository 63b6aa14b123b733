"""Out-of-distribution checks of a replay: is the policy being asked something it was trained on?

Two per-frame checks, summarised by :func:`summarize` and printed by the replay CLI:

* **PSTO statistics** (:func:`psto_statistics`) -- occupied LiDAR cells, the nearest range, the mean
  range of the occupied cells -- against their range in simulated training episodes (:data:`REFERENCE`,
  the 0.5 and 99.5 percentiles; rebuilt with ``python -m psto_mj.sim2real.ood``). A frame outside the
  range on any statistic is flagged (an indoor scene: every cell occupied, walls at 1 m).
* **Action distribution** (:func:`action_flags`) -- the policy's Beta head: *saturated* when it is
  concentrated to a point (``alpha + beta`` above :data:`KAPPA_SATURATED`; the mean then often maps to a
  constant such as 0 m/s) or its mean sits at the speed limit, *near-uniform* when both parameters are
  at their floor of 1 (the policy prefers nothing). The Beta parameters are read from checkpoint (.pt)
  policies through a hook on the actor's MLP; an ONNX export gives only its mean, so only the
  speed-limit check applies there.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from psto_mj.perception.reflection import plain_rows

__all__ = [
    "KAPPA_SATURATED",
    "REFERENCE",
    "BetaProbe",
    "action_flags",
    "psto_statistics",
    "psto_flags",
    "reference_from_simulation",
    "summarize",
]

REFERENCE: dict[str, tuple[float, float]] = {
    "occupied": (0.5556, 0.7469),
    "nearest": (0.1449, 5.6461),
    "mean_range": (2.8543, 8.5223),
}
"""Per-frame PSTO statistics of simulated episodes, (0.5 %, 99.5 %) percentiles: ``occupied`` the
fraction of LiDAR cells with a return, ``nearest`` the nearest range (m), ``mean_range`` the mean range of
the occupied cells (m). Made by :func:`reference_from_simulation` (the command in the module docstring)."""

KAPPA_SATURATED = 500.0
"""alpha + beta above this: the Beta head's standard deviation is under 2.2 % of the action range."""
UNIFORM_FLOOR = 1.1
"""alpha and beta both below this (their floor is 1): the Beta head is close to uniform."""
SPEED_EDGE = 0.99
"""|mean action| at or above this fraction of the speed limit on an axis counts as saturated."""


def psto_statistics(psto: np.ndarray, r_max: float) -> dict[str, np.ndarray]:
    """``{name: (...,)}`` statistics of PSTOs (..., 2, rows, cols) (see :data:`REFERENCE`)."""
    lidar = np.asarray(psto, np.float64)[..., 0, :, :]
    hit = lidar > 0
    count = hit.sum(axis=(-2, -1))
    ranges = np.where(hit, r_max - lidar, 0.0)
    return {
        "occupied": count / (lidar.shape[-2] * lidar.shape[-1]),
        "nearest": r_max - lidar.max(axis=(-2, -1), initial=0.0),
        "mean_range": np.where(count > 0, ranges.sum(axis=(-2, -1)) / np.maximum(count, 1), r_max),
    }


def psto_flags(psto: np.ndarray, r_max: float, reference: dict[str, tuple[float, float]] = REFERENCE) -> dict:
    """``{statistic: (...,) bool}`` where a statistic is outside its reference range."""
    stats = psto_statistics(psto, r_max)
    return {k: (stats[k] < lo) | (stats[k] > hi) for k, (lo, hi) in reference.items()}


def action_flags(
    action: np.ndarray, max_speed: float, alpha: np.ndarray | None = None, beta: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(saturated, near_uniform), each (...,) bool, from actions (..., 2) and, when known, the Beta
    parameters (..., 2)."""
    a = np.asarray(action, np.float64)
    saturated = (np.abs(a) >= SPEED_EDGE * max_speed).any(axis=-1)
    uniform = np.zeros(saturated.shape, bool)
    if alpha is not None and beta is not None:
        saturated |= ((alpha + beta) > KAPPA_SATURATED).any(axis=-1)
        uniform = ((alpha < UNIFORM_FLOOR) & (beta < UNIFORM_FLOOR)).all(axis=-1)
    return saturated, uniform


class BetaProbe:
    """Reads the Beta parameters of a policy's last call (no second forward pass), ``softplus(raw) + 1``
    as rsl-rl's Beta head computes them from the raw output of the actor's MLP: a policy on ONNX
    Runtime returns that raw output as its ``distribution`` output; on torch, a forward hook on the
    MLP keeps it (for a symmetric policy it sees each row and its reflection, and keeps the
    plain rows, as the session's output has them)."""

    def __init__(self, policy: Any) -> None:
        self._raw: Any = None
        self._handle = None
        self._policy = None
        self._source = policy
        session = getattr(policy, "_session", None)
        if session is not None:
            if "distribution" in [o.name for o in session.get_outputs()]:
                self._policy = policy
            return
        plain = getattr(policy, "_plain", None) if getattr(policy, "actor", None) is not None else None
        mlp = getattr(plain, "mlp", None)
        head = type(getattr(plain, "deterministic_output", None)).__name__
        if mlp is not None and "Beta" in head:
            self._handle = mlp.register_forward_hook(self._keep)

    def _keep(self, module: Any, inputs: Any, output: Any) -> None:
        self._raw = output

    @property
    def available(self) -> bool:
        return self._handle is not None or self._policy is not None

    def params(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(alpha, beta), each (N, 2), of the last call; None for policies without a readable Beta head."""
        if self._policy is not None:
            self._raw = self._policy.last_distribution
        if self._raw is None:
            return None
        raw = self._raw.detach().numpy() if hasattr(self._raw, "detach") else self._raw
        raw = np.asarray(raw, np.float64)
        self._raw = None
        if self._policy is None and getattr(self._source, "symmetric", False):
            raw = plain_rows(raw)  # the hook saw [plain rows; reflected rows]
        # softplus(x) + 1 as torch computes it (x itself above its threshold of 20), in numpy: a
        # frame's two tiny tensors are not worth torch's dispatch.
        params = np.where(raw > 20.0, raw, np.log1p(np.exp(np.minimum(raw, 20.0)))) + 1.0
        return params[:, 0], params[:, 1]

    def close(self) -> None:
        if self._handle is not None:
            self._handle.remove()
            self._handle = None


def summarize(
    psto: np.ndarray,
    valid: np.ndarray,
    saturated: np.ndarray,
    uniform: np.ndarray,
    r_max: float,
    pursuers: Sequence[int],
    beta_known: bool,
) -> tuple[dict[str, Any], list[str]]:
    """The replay summary: (a JSON-able dict, text lines). Arrays are (T, P, ...); only valid rows count."""
    flags = psto_flags(np.nan_to_num(psto), r_max)
    stats = psto_statistics(np.nan_to_num(psto), r_max)
    ood = np.zeros(valid.shape, bool)
    for f in flags.values():
        ood |= f
    ood &= valid
    frames = int(valid.any(axis=1).sum())
    out: dict[str, Any] = {"valid_frames": frames, "beta_parameters": beta_known, "pursuers": {}}
    lines = [f"summary: {frames} frame(s) with at least one valid pursuer"]
    for i, d in enumerate(pursuers):
        v = valid[:, i]
        n = int(v.sum())
        if not n:
            out["pursuers"][str(d)] = {"valid": 0}
            lines.append(f"  pursuer {d}: no valid frame")
            continue
        entry = {
            "valid": n,
            "ood_frames": int(ood[:, i].sum()),
            "saturated_frames": int((saturated[:, i] & v).sum()),
            "near_uniform_frames": int((uniform[:, i] & v).sum()),
            "median": {k: float(np.median(s[v, i])) for k, s in stats.items()},
            "outside": {k: int((f[:, i] & v).sum()) for k, f in flags.items()},
        }
        out["pursuers"][str(d)] = entry
        med = ", ".join(f"{k} {x:.3g}" for k, x in entry["median"].items())
        outside = ", ".join(f"{k} {c}" for k, c in entry["outside"].items() if c) or "none"
        lines.append(
            f"  pursuer {d}: {n} valid frames; PSTO outside the training range in {entry['ood_frames']} "
            f"({outside}; medians {med}); action saturated in {entry['saturated_frames']}, near-uniform "
            f"in {entry['near_uniform_frames']}" + ("" if beta_known else " (mean-only check: ONNX policy)")
        )
    ref = ", ".join(f"{k} {lo:.3g}..{hi:.3g}" for k, (lo, hi) in REFERENCE.items())
    lines.append(f"  training range (simulation, 0.5-99.5 %): {ref}")
    out["ood"] = ood
    return out, lines


def reference_from_simulation(episodes: int = 12, steps: int = 150, seed: int = 0) -> dict[str, tuple]:
    """Percentiles of :func:`psto_statistics` over simulated episodes of the training task (obstacle
    counts 0..9 and evader speeds 0.8..2.0 m/s in turn), driven by the shipped policy when there is one,
    else the janosov heuristic."""
    from psto_mj.policies import make_controller
    from psto_mj.policies.learned import shipped_policy_path
    from psto_mj.policies.rollout import run_episode
    from psto_mj.tasks import make_env
    from psto_mj.tasks.lidar import LidarConfig

    controller = make_controller("psto" if shipped_policy_path().is_file() else "janosov")
    values: dict[str, list] = {}
    for e in range(episodes):
        env = make_env(2 + e % 3, (3 * e) % 10, 0.8 + 0.1 * (e % 13), seed=seed + e, episode_steps=steps)

        def on_step(env_: Any, ts: Any, action: Any) -> None:
            for k, v in psto_statistics(np.asarray(ts.observation["psto"]), LidarConfig.r_max).items():
                values.setdefault(k, []).append(np.ravel(v))

        run_episode(env, controller, seed=seed + e, callback=on_step)
    pct = {k: np.percentile(np.concatenate(v), [0.5, 99.5]) for k, v in values.items()}
    return {k: tuple(np.round(q, 4).tolist()) for k, q in pct.items()}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m psto_mj.sim2real.ood``: print :data:`REFERENCE` rebuilt from simulation."""
    p = argparse.ArgumentParser(prog="python -m psto_mj.sim2real.ood", description=main.__doc__)
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print(json.dumps(reference_from_simulation(args.episodes, args.steps, args.seed), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
