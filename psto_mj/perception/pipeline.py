"""From shared state estimates and LiDAR clouds to policy inputs (no MuJoCo).

One implementation for the simulator (:mod:`psto_mj.tasks.perception`), the log replay
(:mod:`psto_mj.sim2real.replay`) and deployment: the effective evader position (eq. 4), the
evader predictor, constant-velocity teammate extrapolation (eq. 9), the world-to-body
transform (eq. 5), the PSTO encoder, and the proprioceptive vector.
"""

from __future__ import annotations

import numba
import numpy as np

from psto_mj.comms import SharedEstimate
from psto_mj.geometry import world_to_body
from psto_mj.perception.predictor import make_predictor
from psto_mj.perception.psto import PSTOConfig, encode_batch, extrapolate_constant_velocity


class IntentEncoder:
    """PSTO observations of a team of pursuers, one call per policy step.

    Args:
        num_pursuers: team size N.
        psto: encoder configuration (``horizon`` and ``step_dt`` set the predictions).
        predictor: evader predictor name (see :func:`psto_mj.perception.predictor.make_predictor`).
        threads: pursuers encoded at once (see :func:`psto_mj.perception.psto.encode_batch`).
    """

    def __init__(self, num_pursuers: int, psto: PSTOConfig, predictor: str = "cv", threads: int = 1) -> None:
        self.n = num_pursuers
        self.cfg = psto
        self.threads = threads
        self.predictor = make_predictor(predictor, psto.horizon, psto.step_dt)
        self._rows = np.arange(num_pursuers)[:, None]
        self._others = np.array(
            [[j for j in range(num_pursuers) if j != i] for i in range(num_pursuers)], dtype=np.int64
        ).reshape(num_pursuers, max(num_pursuers - 1, 0))
        self.reset()

    def reset(self) -> None:
        """Forget the prediction history (new episode or new log)."""
        self.predictor.reset(self.n)
        self._prev_pred: np.ndarray | None = None
        # The body-frame evader (N, K+1, 3) and teammate (N, N-1, K+1, 3) trajectories the last
        # step encoded: what intent_vector() turns into the Separated-Input ablation's vector.
        self.trajectories_body: tuple[np.ndarray, np.ndarray] | None = None

    def step(
        self, clouds: list[np.ndarray], pos: np.ndarray, quat: np.ndarray, est: SharedEstimate
    ) -> tuple[np.ndarray, np.ndarray]:
        """PSTO (N, 2, rows, cols) float32 and the evader trajectory (N, K+1, 3) used, world frame.

        ``clouds``: each pursuer's cloud in its PSTO frame (body axes, origin at the LiDAR);
        ``pos`` / ``quat``: each pursuer's PSTO-frame origin and attitude (N, 3) / (N, 4);
        ``est``: what each pursuer knows of teammates and evader.
        """
        n, cfg = self.n, self.cfg
        # Effective evader position (eq. 4): the live estimate, else the previous prediction.
        p_eff = np.full((n, 3), np.nan)
        p_eff[est.evader_valid] = est.evader[est.evader_valid, :3]
        if self._prev_pred is not None:
            stale = ~est.evader_valid & np.isfinite(self._prev_pred[:, 0, 0])
            p_eff[stale] = self._prev_pred[stale, 0]
        future = self.predictor.step(p_eff, est.evader[:, 3:6], est.evader_valid)
        self._prev_pred = future
        evader_world = np.concatenate([p_eff[:, None], future], axis=1)

        # Teammates (eq. 9) and the evader go to the body frame in one call; each agent's
        # teammates are everyone else, gathered with a precomputed index.
        k1 = cfg.horizon + 1
        rows, others = self._rows, self._others
        team = est.teammates[rows, others]
        mates = extrapolate_constant_velocity(team[..., :3], team[..., 3:6], cfg.horizon, cfg.step_dt)
        mates[~est.teammates_valid[rows, others]] = np.nan
        world = np.concatenate([evader_world, mates.reshape(n, others.shape[1] * k1, 3)], axis=1)
        body = world_to_body(world, pos, quat)
        evader_body, mates_body = body[:, :k1], body[:, k1:].reshape(mates.shape)
        self.trajectories_body = (evader_body, mates_body)
        return encode_batch(clouds, evader_body, mates_body, cfg, self.threads), evader_world


def intent_vector_dim(horizon: int, mate_slots: int) -> int:
    """Width of :func:`intent_vector`: per track (the evader, then ``mate_slots`` teammates) the
    planar position of each of its ``horizon + 1`` points and a valid flag."""
    return (1 + mate_slots) * (2 * (horizon + 1) + 1)


def intent_vector(
    evader_body: np.ndarray, mates_body: np.ndarray, r_max: float, mate_slots: int
) -> np.ndarray:
    """The intent the PSTO projects into its second channel, as a flat vector (N, D) float32.

    The same predicted trajectories (``evader_body`` (N, K+1, 3), ``mates_body`` (N, M, K+1, 3),
    body frame, NaN where unknown) without the grid: per track the planar points in units of
    ``r_max`` and a valid flag, teammates in index order in ``mate_slots`` padded slots (zeros
    and flag 0 where there is no teammate or no estimate). Unlike the PSTO it keeps points out of
    LiDAR range: a vector has no cells to drop them from.
    """
    n, k1 = evader_body.shape[:2]
    m = mates_body.shape[1]
    if m > mate_slots:
        raise ValueError(f"{m} teammates do not fit {mate_slots} slots")
    tracks = np.full((n, 1 + mate_slots, k1, 2), np.nan)
    tracks[:, 0] = evader_body[..., :2]
    tracks[:, 1 : 1 + m] = mates_body[..., :2]
    valid = np.isfinite(tracks).all(axis=(2, 3))
    points = np.where(valid[..., None, None], tracks / r_max, 0.0).reshape(n, 1 + mate_slots, 2 * k1)
    return np.concatenate([points, valid[..., None]], axis=-1).reshape(n, -1).astype(np.float32)


@numba.njit(cache=True)
def _proprio_kernel(quat, vel, omega, prev_action, out) -> None:
    for i in range(quat.shape[0]):
        w, x, y, z = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        vx, vy, vz = vel[i, 0], vel[i, 1], vel[i, 2]
        # v_body = R^T v_world, R from the unit quaternion (w, x, y, z)
        out[i, 4] = (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz
        out[i, 5] = 2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz
        out[i, 6] = 2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w, x, y, z
        out[i, 7], out[i, 8], out[i, 9] = omega[i, 0], omega[i, 1], omega[i, 2]
        out[i, 10], out[i, 11] = prev_action[i, 0], prev_action[i, 1]


def proprio_vector(
    quat: np.ndarray, vel_world: np.ndarray, omega_body: np.ndarray, prev_action: np.ndarray
) -> np.ndarray:
    """(N, 12) float32: attitude quaternion (w, x, y, z), body-frame linear velocity, body rates,
    previous action (the paper's s_proprio)."""
    f64 = np.float64
    out = np.empty((len(quat), 12), dtype=np.float32)
    _proprio_kernel(
        np.ascontiguousarray(quat, f64),
        np.ascontiguousarray(vel_world, f64),
        np.ascontiguousarray(omega_body, f64),
        np.ascontiguousarray(prev_action, f64),
        out,
    )
    return out
