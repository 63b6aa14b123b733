"""Obstacle placement and spawn rule, checked over many seeds."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.tasks import make_env
from psto_mj.tasks.arena import box_clearance, sample_layout
from psto_mj.tasks.config import ArenaConfig


@pytest.mark.parametrize("num_pursuers", [1, 2, 3, 4])
@pytest.mark.parametrize("num_obstacles", [0, 3, 9])
def test_layouts_are_valid_for_many_seeds(num_pursuers, num_obstacles):
    cfg = ArenaConfig()
    min_sep = cfg.obstacle_size * np.sqrt(2) + cfg.obstacle_gap
    for seed in range(150):
        lay = sample_layout(np.random.default_rng(seed), cfg, num_pursuers, num_obstacles, 3.5, 1.6)
        assert lay.obstacles.shape == (num_obstacles, 2)
        assert np.linalg.norm(lay.evader) <= cfg.radius - cfg.evader_spawn_margin
        # Team 3.5 m behind the evader (-x), spread 1.6 m laterally, all inside the arena.
        np.testing.assert_allclose(lay.pursuers[:, 0], lay.evader[0] - 3.5)
        np.testing.assert_allclose(np.sort(lay.pursuers[:, 1]) - lay.evader[1],
                                   (np.arange(num_pursuers) - (num_pursuers - 1) / 2) * 1.6)  # fmt: skip
        assert np.all(np.linalg.norm(lay.pursuers, axis=1) <= cfg.radius - 1.0)
        if num_obstacles:
            assert np.all(np.linalg.norm(lay.obstacles, axis=1) <= cfg.radius - cfg.wall_clearance)
            d = np.linalg.norm(lay.obstacles[:, None] - lay.obstacles[None], axis=-1)
            d[np.diag_indices(num_obstacles)] = np.inf
            assert d.min() >= min_sep
            spawns = np.vstack([lay.evader[None], lay.pursuers])
            assert np.linalg.norm(spawns[:, None] - lay.obstacles[None], axis=-1).min() >= cfg.spawn_clearance
            # Surfaces stay clear of the drones' bodies as well as centres.
            assert box_clearance(spawns, lay.obstacles, cfg.obstacle_size / 2).min() > 1.0


def test_layout_is_deterministic_and_varies_with_seed():
    cfg = ArenaConfig()
    a = sample_layout(np.random.default_rng(3), cfg, 2, 9, 3.5, 1.6)
    b = sample_layout(np.random.default_rng(3), cfg, 2, 9, 3.5, 1.6)
    c = sample_layout(np.random.default_rng(4), cfg, 2, 9, 3.5, 1.6)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    assert not np.array_equal(a.obstacles, c.obstacles)


def test_box_clearance_values():
    centers = np.array([[0.0, 0.0]])
    pts = np.array([[1.0, 0.0], [0.2, 0.2], [1.2, 1.2], [0.0, 0.0]])
    np.testing.assert_allclose(box_clearance(pts, centers, 0.2)[:, 0], [0.8, 0.0, np.hypot(1.0, 1.0), -0.2])


def test_obstacles_move_without_recompiling_and_unused_ones_are_parked():
    env = make_env(2, 4, 1.0, seed=0, perception=False)
    env.reset()
    model_id = id(env.physics.model.ptr)
    for _ in range(3):
        env.reset()
        task = env.task
        geoms = [env.physics.bind(g) for g in task.arena.obstacles]
        xy = np.array([g.xpos[:2] for g in geoms])
        np.testing.assert_allclose(xy[:4], task.obstacles, atol=1e-9)
        assert all(g.xpos[2] < -50 for g in geoms[4:])
    assert id(env.physics.model.ptr) == model_id


def test_impossible_layout_is_a_clear_error():
    cfg = ArenaConfig(radius=3.0, evader_spawn_margin=0.5, wall_clearance=0.5)
    with pytest.raises(RuntimeError, match="could not place 9 obstacles"):
        sample_layout(np.random.default_rng(0), cfg, 2, 9, 1.0, 1.0, max_tries=5)
