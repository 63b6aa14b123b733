"""What each pursuer perceives, once per control step: LiDAR, radio link, prediction, PSTO.

Pipeline per pursuer i: its LiDAR cloud in the body frame; the evader is
observed when it is within LiDAR range and line of sight of i, and every observation is
shared over the lossy, delayed link, where Kalman filters fuse and extrapolate it to now;
teammates' own broadcasts go through the same link. The rest (effective evader position,
prediction, teammate extrapolation, body frame, PSTO) is :class:`psto_mj.perception.pipeline.IntentEncoder`,
which the log replay and deployment run unchanged.
"""

from __future__ import annotations

import mujoco
import numpy as np

from psto_mj.comms import SharedStateEstimator
from psto_mj.geometry import quat_to_mat
from psto_mj.perception.pipeline import IntentEncoder, intent_vector, intent_vector_dim, proprio_vector
from psto_mj.perception.psto import PSTOConfig
from psto_mj.tasks.config import MAX_PURSUERS, TaskConfig
from psto_mj.tasks.kernels import planar_clearance
from psto_mj.tasks.lidar import Lidar, lidar_origins
from psto_mj.tasks.state import DroneStates, Percept

LOS_GEOMGROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
"""Line of sight is blocked by obstacles (group 0); drones are too small to hide the evader."""


INTENT_SLOTS = MAX_PURSUERS - 1
"""Teammate slots of the ``intent`` observation: one width for every team size."""


def intent_dim(psto: PSTOConfig) -> int:
    """Width of the ``intent`` observation for a PSTO configuration (its prediction horizon)."""
    return intent_vector_dim(psto.horizon, INTENT_SLOTS)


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
        self.intent = IntentEncoder(self.n, config.psto, config.predictor)
        self._los_geomid = np.zeros(1, dtype=np.int32)
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        """New episode: new link and filters, new sensor noise, empty prediction history."""
        cfg = self.config
        self.estimator = SharedStateEstimator(self.n, cfg.link, cfg.tracker, rng)
        self.lidar.reset(rng)
        self.intent.reset()
        self._t = -np.inf

    def update(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        t: float,
        state: DroneStates,
        obstacles: np.ndarray,
        rng: np.random.Generator,
    ) -> Percept:
        """Perceive at time ``t`` from the true ``state`` of every drone."""
        cfg, n = self.config, self.n
        if t <= self._t:
            raise ValueError(f"perception time must increase: {t} after {self._t}")
        self._t = t
        pos, quat, vel = state.pos, state.quat, state.vel
        if not cfg.perception:
            return self._ground_truth(pos, vel, obstacles)

        # Each LiDAR's world position, shared by the scan and the line-of-sight test.
        origins = self.lidar.origins(data)
        if cfg.lidar.enabled:
            clouds, min_range = self.lidar.scan(model, data, rng, origins)
        else:
            clouds, min_range = [np.zeros((0, 3), np.float32) for _ in range(n)], np.full(n, np.inf)

        observed = self._line_of_sight(model, data, pos, origins)
        rnd = cfg.randomization
        pos_std, vel_std = rnd.relative_noise if rnd.enabled else (0.0, 0.0)
        own = np.concatenate([pos[:n], vel[:n]], axis=1)
        ev_obs = np.empty((n, 6))
        ev_obs[:, :3], ev_obs[:, 3:] = pos[n], vel[n]
        if pos_std > 0 or vel_std > 0:
            std = np.r_[np.full(3, pos_std), np.full(3, vel_std)]
            own = own + rng.normal(0.0, std, own.shape)
            ev_obs = ev_obs + rng.normal(0.0, std, ev_obs.shape)
        est = self.estimator.step(t, own, ev_obs, observed)
        # The PSTO frame: body axes, origin at the LiDAR (see psto_mj.tasks.lidar).
        origin = lidar_origins(pos[:n], quat_to_mat(quat[:n]))
        psto, evader_world = self.intent.step(clouds, origin, quat[:n], est)

        team = est.teammates.astype(np.float32)
        team[~est.teammates_valid] = np.nan
        evader_est = np.hstack([est.evader, est.evader_valid[:, None]]).astype(np.float32)
        evader_est[~est.evader_valid, :6] = np.nan
        return Percept(
            psto=psto,
            min_range=min_range,
            teammate_est=team,
            evader_est=evader_est,
            evader_observed=observed,
            clouds=clouds,
            evader_prediction=evader_world,
            intent=intent_vector(*self.intent.trajectories_body, cfg.psto.r_max, INTENT_SLOTS),
        )

    def _ground_truth(self, pos: np.ndarray, vel: np.ndarray, obstacles: np.ndarray) -> Percept:
        """Perception switched off: exact states, empty clouds, a zero PSTO, and as the nearest
        range the planar clearance to obstacles and wall (so the reward's safety term still acts)."""
        n, p, arena = self.n, self.config.psto, self.config.arena
        # Filled in place rather than stacked: this path is the physics benchmark's, where every
        # microsecond of Python shows (the environment benchmark).
        team = np.empty((n, n, 6), np.float32)
        team[:, :, :3] = pos[:n]
        team[:, :, 3:] = vel[:n]
        evader = np.ones((n, 7), np.float32)
        evader[:, :3] = pos[n]
        evader[:, 3:6] = vel[n]
        clearance = np.empty(n)
        boxes = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 2)
        planar_clearance(pos, boxes, arena.obstacle_size / 2, arena.radius, clearance)
        return Percept(
            psto=np.zeros((n, 2, p.rows, p.cols), np.float32),
            min_range=clearance,
            teammate_est=team,
            evader_est=evader,
            evader_observed=np.ones(n, dtype=bool),
            clouds=[np.zeros((0, 3), np.float32) for _ in range(n)],
            evader_prediction=np.full((n, p.horizon + 1, 3), np.nan),
            intent=np.zeros((n, intent_dim(p)), np.float32),
        )

    def _line_of_sight(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        pos: np.ndarray,
        origins: list[np.ndarray] | None = None,
    ) -> np.ndarray:
        """(N,) whether each pursuer sees the evader: within LiDAR range and not behind an
        obstacle. ``origins``: the LiDARs' world positions, if the caller has them."""
        n = self.n
        if origins is None:
            origins = self.lidar.origins(data)
        out = np.zeros(n, dtype=bool)
        target = pos[n]
        for i, (body, origin) in enumerate(zip(self.lidar.body_ids, origins, strict=True)):
            delta = target - origin
            dist = float(np.linalg.norm(delta))
            if dist > self.config.lidar.r_max:
                continue
            hit = mujoco.mj_ray(
                model, data, origin, delta / dist, LOS_GEOMGROUP, 1, int(body), self._los_geomid
            )
            out[i] = hit < 0 or hit > dist
        return out

    def proprio(self, state: DroneStates, prev_action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(N, 12) proprioception (see :func:`psto_mj.perception.pipeline.proprio_vector`), with the
        randomisation's sensor noise when it is enabled."""
        n = self.n
        out = proprio_vector(state.quat[:n], state.vel[:n], state.omega[:n], prev_action)
        rnd = self.config.randomization
        if rnd.enabled:
            q_std, v_std, w_std = rnd.proprio_noise
            std = np.r_[np.full(4, q_std), np.full(3, v_std), np.full(3, w_std), np.zeros(2)]
            out = out + rng.normal(0.0, std, out.shape).astype(np.float32)
            out[:, :4] /= np.linalg.norm(out[:, :4], axis=1, keepdims=True)
        return out
