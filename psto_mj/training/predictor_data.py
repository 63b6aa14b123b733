"""The evader predictor's data: evader tracks from simulated episodes of the pursuit task.

Episodes run the real task (LiDAR off, which only the pursuers' obstacle avoidance uses) with
heuristic teams (``janosov``, ``apf``, ``angelani``, some pursuers random-walking) or
all-random-walk teams, evader speeds uniform in 0.8-2.0 m/s, 2-4 pursuers, 0-9 obstacles; the
evader's true xy is recorded at the policy rate (10 Hz). Everything about an episode follows
from its seed (:func:`episode_spec`), so tracks are the same in any process and any order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from psto_mj.evaluation.parallel import EnvCache, map_jobs, single_threaded_torch
from psto_mj.geometry import yaw_from_quat
from psto_mj.policies.base import Controller
from psto_mj.tasks.config import MAX_PURSUERS, TaskConfig

TEAMS = ("janosov", "apf", "angelani", "random")
EVAL_SPEEDS = (0.8, 1.0, 1.2, 1.4, 1.6, 2.0)
EVAL_SEED_OFFSET = 1_000_003
"""Held-out episodes use seeds from ``seed + EVAL_SEED_OFFSET`` on: no overlap with training."""
SEED_STRIDE = 100_003
"""Episode seeds of run seed ``s`` start at ``s * SEED_STRIDE``."""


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


_ENVS = EnvCache(size=MAX_PURSUERS)
"""This process's environments by (team size, episode length); obstacles and evader speed are
episode conditions (``configure_episodes``), so a world compiles once per team size."""


def simulate_track(seed: int, speed: float | None = None, episode_steps: int | None = None) -> Track:
    """Run the episode ``seed`` and record the evader (``speed`` fixes the evader speed)."""
    from psto_mj.policies import make_controller
    from psto_mj.policies.rollout import run_episode
    from psto_mj.tasks import make_env

    spec = episode_spec(seed, speed)
    overrides: dict = {"lidar.enabled": False}
    if episode_steps is not None:
        overrides["episode_steps"] = int(episode_steps)
    conditions = {"num_obstacles": spec["num_obstacles"], "evader_speed": spec["evader_speed"]}
    env = _ENVS.get(
        (spec["num_pursuers"], episode_steps),
        lambda: make_env(spec["num_pursuers"], seed=seed, **conditions, **overrides),
    )
    env.task.configure_episodes(**conditions)
    team = spec["team"]
    base = None if team == "random" else make_controller(team)
    ctrl = (
        base if not spec["walkers"].any() else MixedTeam(base, spec["walkers"], np.random.default_rng(seed))
    )
    xs: list[np.ndarray] = []
    vs: list[np.ndarray] = []

    def record(env, ts, action) -> None:
        st = env.task.state  # views of MuJoCo's state: copied
        xs.append(st.pos[-1].copy())
        vs.append(st.vel[-1, :2].copy())

    run_episode(env, ctrl, seed=seed, callback=record)  # reseeds: the episode is the seed's
    pos = np.array(xs)
    return Track(pos[:, :2], np.array(vs), float(pos[0, 2]), spec["evader_speed"], team, seed)


def _simulate(job: tuple[int, float | None, int | None]) -> Track:
    return simulate_track(*job)


def simulate_tracks(
    seeds: list[int],
    speeds: list[float | None],
    desc: str,
    episode_steps: int | None = None,
    workers: int = 1,
) -> list[Track]:
    """Tracks of several episodes in seed order, in ``workers`` processes, with a progress bar."""
    jobs = [(s, v, episode_steps) for s, v in zip(seeds, speeds)]
    # In this process, torch keeps the caller's thread count (the fit runs on it next).
    init = single_threaded_torch if workers > 1 else None
    try:
        results = map_jobs(_simulate, jobs, workers, initializer=init)
        return list(tqdm(results, total=len(jobs), desc=desc, unit="ep", leave=False))
    finally:
        _ENVS.clear()


def training_seeds(seed: int, episodes: int) -> list[int]:
    """The training episodes' seeds of run seed ``seed``."""
    return [seed * SEED_STRIDE + i for i in range(episodes)]


def held_out_episodes(seed: int, per_speed: int) -> tuple[list[int], list[float]]:
    """Seeds and evader speeds of the held-out episodes: ``per_speed`` at each of EVAL_SPEEDS."""
    seeds, speeds = [], []
    for j, v in enumerate(EVAL_SPEEDS):
        for i in range(per_speed):
            seeds.append(seed * SEED_STRIDE + EVAL_SEED_OFFSET + j * 1000 + i)
            speeds.append(v)
    return seeds, speeds
