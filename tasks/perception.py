"""What each pursuer perceives, once per control step: LiDAR, radio link, prediction, PSTO.

Pipeline per pursuer i (SPEC sections 3-6): its LiDAR cloud in the body frame; the evader is
observed when it is within LiDAR range and line of sight of i, and every observation is
shared over the lossy, delayed link, where Kalman filters fuse and extrapolate it to now;
teammates' own broadcasts go through the same link. The effective evader position is the
estimate when i has a live track, else the previous prediction (the paper's eq. 4); the
predictor turns its history into ``horizon`` waypoints; teammates are extrapolated at
constant velocity (eq. 9). Everything is moved into i's body frame (eq. 5) and encoded by
:func:`psto_mj.psto.encode_batch`, the same encoder the log replay and deployment use.
"""

from __future__ import annotations

import mujoco
import numpy as np

from psto_mj.comms import SharedStateEstimator
from psto_mj.geometry import quat_to_mat, world_to_body
from psto_mj.predictor import make_predictor
from psto_mj.psto import encode_batch, extrapolate_constant_velocity
from psto_mj.tasks.config import TaskConfig
from psto_mj.tasks.lidar import LIDAR_OFFSET, Lidar

LOS_GEOMGROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
"""Line of sight is blocked by obstacles (group 0); drones are too small to hide the evader."""


class Perception:
    """The perception pipeline of a team of pursuers in one world.

    Args:
        config: the task configuration (LiDAR, link, tracker, PSTO, randomisation).
        lidar: the team's LiDAR (already bound to the drones' bodies).
    """

    def __init__(self, config: TaskConfig, lidar: Lidar) -> None:
        self.config = config
        self.lidar = lidar
        self.n = config.num_pursuers
        self.predictor = make_predictor(config.predictor, config.psto.horizon, config.control_dt)
        self._los_geomid = np.zeros(1, dtype=np.int32)
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        """New episode: new link and filters, new sensor noise, empty prediction history."""
        cfg = self.config
        self.estimator = SharedStateEstimator(self.n, cfg.link, cfg.tracker, rng)
        self.lidar.reset(rng)
        self.predictor.reset(self.n)
        self._prev_pred: np.ndarray | None = None  # (N, K, 3) world
        self._t = -np.inf

    def update(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        t: float,
        state: dict[str, np.ndarray],
        obstacles: np.ndarray,
        rng: np.random.Generator,
    ) -> dict[str, object]:
        """Perceive at time ``t`` from the true ``state`` (arrays (N+1, .), evader last)."""
        cfg, n = self.config, self.n
        if t <= self._t:
            raise ValueError(f"perception time must increase: {t} after {self._t}")
        self._t = t
        pos, quat, vel = state["pos"], state["quat"], state["vel"]

        if cfg.lidar.enabled:
            clouds, min_range = self.lidar.scan(model, data, rng)
        else:
            clouds, min_range = [np.zeros((0, 3), np.float32) for _ in range(n)], np.full(n, np.inf)

        observed = self._line_of_sight(model, data, pos)
        rnd = cfg.randomization
        pos_std, vel_std = rnd.relative_noise if rnd.enabled else (0.0, 0.0)
        own = np.hstack([pos[:n], vel[:n]])
        ev_obs = np.tile(np.hstack([pos[n], vel[n]]), (n, 1))
        if pos_std > 0 or vel_std > 0:
            std = np.r_[np.full(3, pos_std), np.full(3, vel_std)]
            own = own + rng.normal(0.0, std, own.shape)
            ev_obs = ev_obs + rng.normal(0.0, std, ev_obs.shape)
        est = self.estimator.step(t, own, ev_obs, observed)

        # Effective evader position (eq. 4): live estimate, else the previous prediction.
        p_eff = np.full((n, 3), np.nan)
        p_eff[est.evader_valid] = est.evader[est.evader_valid, :3]
        if self._prev_pred is not None:
            stale = ~est.evader_valid & np.isfinite(self._prev_pred[:, 0, 0])
            p_eff[stale] = self._prev_pred[stale, 0]
        future = self.predictor.step(p_eff, est.evader[:, 3:6], est.evader_valid)
        self._prev_pred = future
        evader_world = np.concatenate([p_eff[:, None], future], axis=1)  # (N, K+1, 3)

        horizon = cfg.psto.horizon
        mates = np.full((n, max(n - 1, 0), horizon + 1, 3), np.nan)
        for i in range(n):
            others = [j for j in range(n) if j != i]
            if not others:
                continue
            ok = est.teammates_valid[i, others]
            traj = extrapolate_constant_velocity(
                est.teammates[i, others, :3], est.teammates[i, others, 3:6], horizon, cfg.control_dt
            )
            traj[~ok] = np.nan
            mates[i] = traj
        body_pos, body_quat = pos[:n], quat[:n]
        evader_body = world_to_body(evader_world, body_pos, body_quat)
        mates_body = world_to_body(mates.reshape(n, -1, 3), body_pos, body_quat).reshape(mates.shape)
        psto = encode_batch(clouds, evader_body, mates_body, cfg.psto)

        team = est.teammates.astype(np.float32)
        team[~est.teammates_valid] = np.nan
        evader_est = np.hstack([est.evader, est.evader_valid[:, None]]).astype(np.float32)
        evader_est[~est.evader_valid, :6] = np.nan
        return {
            "psto": psto,
            "min_range": min_range,
            "teammate_est": team,
            "evader_est": evader_est,
            "evader_observed": observed,
            "clouds": clouds,
            "evader_prediction": evader_world,
        }

    def _line_of_sight(self, model: mujoco.MjModel, data: mujoco.MjData, pos: np.ndarray) -> np.ndarray:
        """(N,) whether each pursuer sees the evader: within LiDAR range and not behind an obstacle."""
        n = self.n
        out = np.zeros(n, dtype=bool)
        target = pos[n]
        for i, body in enumerate(self.lidar.body_ids):
            origin = data.xpos[body] + data.xmat[body].reshape(3, 3) @ LIDAR_OFFSET
            delta = target - origin
            dist = float(np.linalg.norm(delta))
            if dist > self.config.lidar.r_max:
                continue
            hit = mujoco.mj_ray(
                model, data, origin, delta / dist, LOS_GEOMGROUP, 1, int(body), self._los_geomid
            )
            out[i] = hit < 0 or hit > dist
        return out

    def proprio(
        self, state: dict[str, np.ndarray], prev_action: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """(N, 12): quaternion (w, x, y, z), body linear velocity, body rates, previous action."""
        n = self.n
        quat = state["quat"][:n].copy()
        rot = quat_to_mat(quat)
        v_body = np.einsum("nji,nj->ni", rot, state["vel"][:n])
        omega = state["omega"][:n].copy()
        rnd = self.config.randomization
        if rnd.enabled:
            q_std, v_std, w_std = rnd.proprio_noise
            quat += rng.normal(0.0, q_std, quat.shape)
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
            v_body += rng.normal(0.0, v_std, v_body.shape)
            omega += rng.normal(0.0, w_std, omega.shape)
        return np.hstack([quat, v_body, omega, prev_action]).astype(np.float32)
