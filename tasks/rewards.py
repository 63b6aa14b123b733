"""The paper's shared reward (Sec. III-C-3) as a pure function of the team's state.

Notation follows the paper: r_ij = p_j - p_i, u_ij = r_ij / |r_ij|, i a pursuer, e the evader.
The dense terms run in a numba kernel because they are computed every control step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from psto_mj.tasks.config import RewardConfig

WEIGHTS = {
    "pursuit": "w_pursuit",
    "coordination": "w_coord",
    "formation": "w_form",
    "safety": "w_safety",
    "time": "w_time",
}
"""Each dense term and the :class:`RewardConfig` field that weights it: the one scales mapping."""
TERMS = tuple(WEIGHTS)
SPARSE = ("capture", "collision", "escape", "timeout")
"""Outcomes with a sparse reward, each the :class:`RewardConfig` field of that name."""


def scales(cfg: RewardConfig) -> dict[str, float]:
    """The weight of every dense term, by term name."""
    return {term: getattr(cfg, field) for term, field in WEIGHTS.items()}


@numba.njit(cache=True)
def _dense_kernel(pos, vel, epos, evel, min_range, d_des, sigma, d_safety, at_evader):
    n = pos.shape[0]
    closing = np.empty(n)
    uie = np.empty((n, 2))
    for i in range(n):
        dx, dy = epos[0] - pos[i, 0], epos[1] - pos[i, 1]
        d = math.sqrt(dx * dx + dy * dy)
        ux, uy = (dx / d, dy / d) if d > 1e-9 else (0.0, 0.0)
        uie[i, 0], uie[i, 1] = ux, uy
        closing[i] = (vel[i, 0] - evel[0]) * ux + (vel[i, 1] - evel[1]) * uy
    pursuit = closing.mean() + closing.min()

    coordination, formation = 0.0, 0.0
    if n > 1:
        total, pairs = 0.0, 0
        for i in range(n):
            best, bj = np.inf, 0
            for j in range(n):
                if j != i:
                    d = math.sqrt((pos[j, 0] - pos[i, 0]) ** 2 + (pos[j, 1] - pos[i, 1]) ** 2)
                    if j > i:
                        total += d
                        pairs += 1
                    if d < best:
                        best, bj = d, j
            if at_evader:
                # The angle at the evader between i and its closest teammate: pi when they flank it.
                ux, uy = pos[bj, 0] - epos[0], pos[bj, 1] - epos[1]
                d = math.sqrt(ux * ux + uy * uy)
                if d > 1e-9:
                    ux, uy = ux / d, uy / d
                cosang = min(max(-(ux * uie[i, 0] + uy * uie[i, 1]), -1.0), 1.0)
            else:
                ux, uy = pos[bj, 0] - pos[i, 0], pos[bj, 1] - pos[i, 1]
                if best > 1e-9:
                    ux, uy = ux / best, uy / best
                cosang = min(max(ux * uie[i, 0] + uy * uie[i, 1], -1.0), 1.0)
            formation += math.acos(cosang) / n
        d_mean = total / pairs
        coordination = math.exp(-((d_mean - d_des) ** 2) / (2.0 * sigma * sigma))

    safety = 0.0
    for i in range(n):
        safety += math.log(min(1.0, max(min_range[i], 1e-3) / d_safety)) / n
    return pursuit, coordination, formation, safety


def dense_terms(
    pos: np.ndarray,
    vel: np.ndarray,
    evader_pos: np.ndarray,
    evader_vel: np.ndarray,
    min_range: np.ndarray,
    cfg: RewardConfig,
) -> dict[str, float]:
    """Unweighted dense terms for pursuer positions / velocities (N, 2), the evader's (2,), and
    each pursuer's minimum LiDAR range (N,) (inf when nothing is in range):

    - pursuit: mean_i v_i + min_i v_i, with closing speed v_i = (v_i - v_e) . u_ie;
    - coordination: exp(-(d_mean - d_des)^2 / (2 sigma^2)), d_mean over all pairs (0 for N = 1);
    - formation: mean_i arccos(u_ci . u_ie), u_ci towards i's closest teammate (0 for N = 1);
      with ``cfg.formation == "evader"`` the angle at the evader instead, arccos(u_ei . u_ec);
    - safety: mean_i log(min(1, d_min_i / d_safety));
    - time: -1.
    """
    f64 = np.float64
    pursuit, coordination, formation, safety = _dense_kernel(
        np.ascontiguousarray(pos, f64),
        np.ascontiguousarray(vel, f64),
        np.ascontiguousarray(evader_pos, f64),
        np.ascontiguousarray(evader_vel, f64),
        np.ascontiguousarray(min_range, f64),
        cfg.d_des,
        cfg.sigma_coord,
        cfg.d_safety,
        cfg.formation == "evader",
    )
    return {
        "pursuit": pursuit,
        "coordination": coordination,
        "formation": formation,
        "safety": safety,
        "time": -1.0,
    }


def total_reward(terms: dict[str, float], outcome: str, cfg: RewardConfig) -> float:
    """r = sum_k w_k r_k + the sparse reward of the episode's outcome (0 while running)."""
    w = scales(cfg)
    dense = sum(w[term] * terms[term] for term in TERMS)
    return float(dense + (getattr(cfg, outcome) if outcome in SPARSE else 0.0))
