"""Circular arena: floor, boundary wall of box segments, and a pool of movable box obstacles.

Obstacles are static world geoms created once (``MAX_OBSTACLES`` of them) and moved per
episode by writing ``geom_pos``; unused ones are parked far below the floor, out of reach of
rays and contacts. Nothing is recompiled between episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dm_control import composer

from psto_mj.tasks.config import MAX_OBSTACLES, ArenaConfig

OBSTACLE_GROUP = 0
WALL_GROUP = 4
FLOOR_GROUP = 1
PARK_POSITION = np.array([0.0, 0.0, -100.0])


class CircularArena(composer.Arena):
    """The arena entity.

    Args:
        config: geometry of the arena.
        name: model name.
    """

    def _build(self, config: ArenaConfig | None = None, name: str = "arena") -> None:
        super()._build(name=name)
        self._config = cfg = config or ArenaConfig()
        root = self._mjcf_root
        root.visual.headlight.ambient = (0.45, 0.45, 0.45)
        root.visual.headlight.diffuse = (0.6, 0.6, 0.6)
        root.visual.quality.shadowsize = 0
        getattr(root.visual, "global").offwidth = 1280
        getattr(root.visual, "global").offheight = 960
        root.asset.add(
            "texture",
            name="grid",
            type="2d",
            builtin="checker",
            rgb1=(0.32, 0.36, 0.34),
            rgb2=(0.28, 0.31, 0.3),
            width=512,
            height=512,
            mark="edge",
            markrgb=(0.4, 0.44, 0.42),
        )
        root.asset.add("material", name="grid", texture="grid", texrepeat=(9, 9), reflectance=0.0)
        root.asset.add("material", name="wall", rgba=(0.55, 0.75, 1.0, 0.25))
        root.asset.add("material", name="obstacle", rgba=(0.3, 0.75, 0.35, 1.0))
        extent = cfg.radius + 1.5
        self._floor = root.worldbody.add(
            "geom",
            name="floor",
            type="plane",
            size=(extent, extent, 0.1),
            material="grid",
            contype=1,
            conaffinity=0,
            group=FLOOR_GROUP,
        )
        self._wall = []
        n = cfg.wall_segments
        half_thick = 0.05
        # The inner faces of the polygon are tangent to the circle of the arena's radius.
        half_len = cfg.radius * np.tan(np.pi / n) + half_thick
        for k in range(n):
            a = 2 * np.pi * k / n
            r = cfg.radius + half_thick
            self._wall.append(
                root.worldbody.add(
                    "geom",
                    name=f"wall_{k}",
                    type="box",
                    size=(half_thick, half_len, cfg.wall_height / 2),
                    pos=(r * np.cos(a), r * np.sin(a), cfg.wall_height / 2),
                    euler=(0, 0, a),
                    material="wall",
                    contype=2,
                    conaffinity=0,
                    group=WALL_GROUP,
                )
            )
        h = cfg.obstacle_size / 2
        self._obstacles = [
            root.worldbody.add(
                "geom",
                name=f"obstacle_{k}",
                type="box",
                size=(h, h, cfg.obstacle_height / 2),
                pos=PARK_POSITION + (0, 0, -3 * k),
                material="obstacle",
                contype=1,
                conaffinity=0,
                group=OBSTACLE_GROUP,
            )
            for k in range(MAX_OBSTACLES)
        ]
        root.worldbody.add("light", pos=(0, 0, 12), dir=(0, 0, -1), diffuse=(0.5, 0.5, 0.5), castshadow=False)
        root.worldbody.add("camera", name="top", pos=(0, 0, 24.5), xyaxes=(1, 0, 0, 0, 1, 0), fovy=45)

    @property
    def config(self) -> ArenaConfig:
        return self._config

    @property
    def obstacles(self) -> list:
        return self._obstacles

    @property
    def wall(self) -> list:
        return self._wall

    @property
    def floor(self):
        return self._floor

    def place_obstacles(self, physics, centers: np.ndarray) -> None:
        """Move the first ``len(centers)`` obstacles to the (K, 2) centres; park the rest."""
        centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
        z = self._config.obstacle_height / 2
        for k, geom in enumerate(self._obstacles):
            pos = (centers[k, 0], centers[k, 1], z) if k < len(centers) else PARK_POSITION + (0, 0, -3 * k)
            physics.bind(geom).pos = pos


@dataclass(frozen=True)
class Layout:
    """Where everyone starts: evader (2,), pursuers (N, 2) and obstacle centres (K, 2)."""

    evader: np.ndarray
    pursuers: np.ndarray
    obstacles: np.ndarray


def box_clearance(points: np.ndarray, centers: np.ndarray, half_size: float) -> np.ndarray:
    """Planar distances (P, K) from points (P, 2) to the surfaces of axis-aligned square boxes."""
    d = np.abs(points[:, None, :] - centers[None, :, :]) - half_size
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    inside = np.minimum(np.max(d, axis=-1), 0.0)
    return outside + inside


def sample_layout(
    rng: np.random.Generator,
    cfg: ArenaConfig,
    num_pursuers: int,
    num_obstacles: int,
    spawn_distance: float,
    spawn_spread: float,
    max_tries: int = 200,
) -> Layout:
    """Sample a valid start: the spawn first, then obstacles clear of it.

    The evader starts uniformly in the free disc; the team ``spawn_distance`` behind it (-x),
    spread laterally by ``spawn_spread``. Obstacles are uniform in the disc
    ``radius - wall_clearance``, at least ``obstacle_size * sqrt(2) + obstacle_gap`` apart
    (so the gap holds at any relative placement) and ``spawn_clearance`` from every spawn.
    """
    offsets = (np.arange(num_pursuers) - (num_pursuers - 1) / 2) * spawn_spread
    min_sep = cfg.obstacle_size * np.sqrt(2) + cfg.obstacle_gap
    r_obs = cfg.radius - cfg.wall_clearance
    r_evader = cfg.radius - cfg.evader_spawn_margin
    for _ in range(max_tries):
        evader = _uniform_disc(rng, r_evader)
        pursuers = np.stack([np.full(num_pursuers, evader[0] - spawn_distance), evader[1] + offsets], axis=-1)
        if np.any(np.linalg.norm(pursuers, axis=-1) > cfg.radius - 1.0):
            continue
        spawns = np.vstack([evader[None], pursuers])
        obstacles = np.empty((0, 2))
        for _ in range(50 * max(num_obstacles, 1)):
            if len(obstacles) == num_obstacles:
                break
            c = _uniform_disc(rng, r_obs)
            if np.min(np.linalg.norm(spawns - c, axis=-1)) < cfg.spawn_clearance:
                continue
            if len(obstacles) and np.min(np.linalg.norm(obstacles - c, axis=-1)) < min_sep:
                continue
            obstacles = np.vstack([obstacles, c])
        if len(obstacles) == num_obstacles:
            return Layout(evader=evader, pursuers=pursuers, obstacles=obstacles)
    raise RuntimeError(
        f"could not place {num_obstacles} obstacles and {num_pursuers} pursuers in a {cfg.radius} m arena "
        f"after {max_tries} tries; lower obstacle_gap or spawn_clearance"
    )


def _uniform_disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform())
    a = rng.uniform(-np.pi, np.pi)
    return np.array([r * np.cos(a), r * np.sin(a)])
