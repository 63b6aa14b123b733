"""The paper's shared reward (Sec. III-C-3) as pure functions of the team's state.

Notation follows the paper: r_ij = p_j - p_i, u_ij = r_ij / |r_ij|, i a pursuer, e the evader.
"""

from __future__ import annotations

import numpy as np

from psto_mj.geometry import unit
from psto_mj.tasks.config import RewardConfig

TERMS = ("pursuit", "coordination", "formation", "safety", "time")


def dense_terms(
    pos: np.ndarray,
    vel: np.ndarray,
    evader_pos: np.ndarray,
    evader_vel: np.ndarray,
    min_range: np.ndarray,
    cfg: RewardConfig,
) -> dict[str, float]:
    """Unweighted dense terms for pursuer positions / velocities (N, 2|3), the evader's (2|3,),
    and each pursuer's minimum LiDAR range (N,) (inf when nothing is in range)."""
    n = len(pos)
    u_ie = unit(evader_pos[None, :] - pos)
    closing = np.einsum("ij,ij->i", vel - evader_vel[None, :], u_ie)
    pursuit = float(closing.mean() + closing.min())

    coordination = formation = 0.0
    if n > 1:
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        iu = np.triu_indices(n, 1)
        d_mean = float(dist[iu].mean())
        coordination = float(np.exp(-((d_mean - cfg.d_des) ** 2) / (2 * cfg.sigma_coord**2)))
        np.fill_diagonal(dist, np.inf)
        closest = np.argmin(dist, axis=1)
        u_c = unit(pos[closest] - pos)
        cosang = np.clip(np.einsum("ij,ij->i", u_c, u_ie), -1.0, 1.0)
        formation = float(np.arccos(cosang).mean())

    d_hat = np.minimum(1.0, np.maximum(min_range, 1e-3) / cfg.d_safety)
    safety = float(np.log(d_hat).mean())
    return {
        "pursuit": pursuit,
        "coordination": coordination,
        "formation": formation,
        "safety": safety,
        "time": -1.0,
    }


def total_reward(terms: dict[str, float], outcome: str, cfg: RewardConfig) -> float:
    """r = sum_k w_k r_k + the sparse reward of the episode's outcome (0 while running)."""
    dense = (
        cfg.w_pursuit * terms["pursuit"]
        + cfg.w_coord * terms["coordination"]
        + cfg.w_form * terms["formation"]
        + cfg.w_safety * terms["safety"]
        + cfg.w_time * terms["time"]
    )
    sparse = {
        "capture": cfg.capture,
        "collision": cfg.collision,
        "escape": cfg.escape,
        "timeout": cfg.timeout,
    }
    return float(dense + sparse.get(outcome, 0.0))
