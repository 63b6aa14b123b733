"""The rangefinder-array LiDAR against geometry, its noise model and its ray patterns."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from psto_mj.perception.boundary import cast_boundary
from psto_mj.perception.psto import PSTOConfig, project
from psto_mj.tasks import make_env
from psto_mj.tasks.lidar import LIDAR_OFFSET, LidarConfig, LidarNoise, grid_pattern, livox_pattern


def place(env, drones_xy, obstacles_xy):
    """Teleport drones (pursuers first, evader last) and obstacles, then forward."""
    task, physics = env.task, env.physics
    task.arena.place_obstacles(physics, np.asarray(obstacles_xy, dtype=float).reshape(-1, 2))
    task.obstacles = np.asarray(obstacles_xy, dtype=float).reshape(-1, 2)
    q = physics.data.qpos
    for i, xy in enumerate(drones_xy):
        a = task._layout["qpos"][i]
        q[a : a + 7] = (xy[0], xy[1], 1.0, 1, 0, 0, 0)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)


def scan(env):
    task = env.task
    return task._perception.lidar.scan(env.physics.model.ptr, env.physics.data.ptr, np.random.default_rng(0))


def test_analytic_boundary_equals_mujoco_rays_on_the_wall_geoms():
    env = make_env(1, 0, 1.0, seed=0, perception=False)
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    arena = env.task.config.arena
    wall_only = np.array([0, 0, 0, 0, 1, 0], dtype=np.uint8)
    floor_only = np.array([0, 1, 0, 0, 0, 0], dtype=np.uint8)
    rng = np.random.default_rng(0)
    for _ in range(20):
        r, a = 8.6 * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
        origin = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.3, 2.0)])
        dirs = rng.normal(size=(300, 3))
        dirs[:, 2] *= 0.4
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        analytic = cast_boundary(origin, dirs, arena.radius, arena.wall_segments, arena.wall_height)
        best = np.full(len(dirs), np.inf)
        for group in (wall_only, floor_only):
            gid, dist = np.zeros(len(dirs), np.int32), np.zeros(len(dirs))
            mujoco.mj_multiRay(
                model, data, origin, dirs.ravel(), group, 1, -1, gid, dist, None, len(dirs), 100.0
            )
            best = np.minimum(best, np.where(gid >= 0, dist, np.inf))
        np.testing.assert_allclose(analytic, best, rtol=1e-9, atol=1e-9)


def test_ranges_to_a_box_match_geometry_without_noise():
    env = make_env(1, 1, 1.0, seed=0, **{"lidar.noise": False})
    env.reset()
    place(env, [(0.0, 0.0), (-5.0, -5.0)], [(3.0, 0.0)])
    clouds, min_range = scan(env)
    rel = clouds[0].astype(np.float64)  # sensor frame: rays start at the origin
    rng_ = np.linalg.norm(rel, axis=1)
    az = np.arctan2(rel[:, 1], rel[:, 0])
    el = np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1]))
    # Rays that hit the box's front face x = 2.8 (|y| < 0.2, z < 2.5): range = 2.8 / (cos az cos el).
    face = (np.abs(az) < np.arctan(0.19 / 2.8)) & (np.abs(rel[:, 0] - 2.8) < 1e-3)
    assert face.sum() >= 6  # one column, every row that reaches it
    np.testing.assert_allclose(rng_[face], 2.8 / (np.cos(az[face]) * np.cos(el[face])), rtol=1e-6)
    # The nearest rays: column centres at +-1.5 deg azimuth, row centre 2.5 deg elevation.
    assert min_range[0] == pytest.approx(2.8 / (np.cos(np.deg2rad(1.5)) * np.cos(np.deg2rad(2.5))), rel=1e-6)
    # Everything else is the wall (radius 9 from the centre) or the floor (z = 0 in the world).
    world = rel + LIDAR_OFFSET + np.array([0.0, 0.0, 1.0])
    other = ~face & (np.abs(world[:, 2]) > 1e-6) & (rng_ > 3.5)
    np.testing.assert_allclose(
        np.hypot(world[other, 0], world[other, 1]), 9.0, atol=0.012
    )  # polygon vs circle
    assert np.all(rng_ > 0.35)  # its own body is excluded


def test_noise_statistics_match_the_config():
    cfg = LidarConfig(range_std=(0.02, 0.02), range_bias=(0.01, 0.01), range_scale=(1.0, 1.0),
                      dropout=(0.1, 0.1), spurious=(0.0, 0.0))  # fmt: skip
    rng = np.random.default_rng(0)
    noise = LidarNoise.sample(cfg, rng)
    truth = np.full(200_000, 5.0)
    out = noise.apply(truth, 10.0, rng)
    kept = np.isfinite(out)
    assert kept.mean() == pytest.approx(0.9, abs=0.005)
    assert (out[kept] - truth[kept]).mean() == pytest.approx(0.01, abs=5e-4)
    assert (out[kept] - truth[kept]).std() == pytest.approx(0.02, rel=0.02)
    spur = LidarNoise(spurious=0.05).apply(np.full(100_000, np.inf), 10.0, rng)
    assert np.isfinite(spur).mean() == pytest.approx(0.05, abs=0.003)
    assert spur[np.isfinite(spur)].max() < 10.0
    off = LidarNoise.sample(LidarConfig(noise=False), rng)
    np.testing.assert_array_equal(off.apply(truth, 10.0, rng), truth)


def test_noisy_scan_stays_within_the_configured_noise():
    env = make_env(1, 1, 1.0, seed=0, **{"lidar.dropout": (0.0, 0.0), "lidar.spurious": (0.0, 0.0)})
    env.reset()
    place(env, [(0.0, 0.0), (-5.0, -5.0)], [(3.0, 0.0)])
    noise = env.task._perception.lidar.noise[0]
    clouds, _ = scan(env)
    rel = clouds[0].astype(np.float64)
    az = np.arctan2(rel[:, 1], rel[:, 0])
    face = np.abs(az) < np.arctan(0.19 / 2.8)
    el = np.arctan2(rel[face, 2], np.hypot(rel[face, 0], rel[face, 1]))
    expected = 2.8 / (np.cos(az[face]) * np.cos(el)) * noise.scale + noise.bias
    err = np.linalg.norm(rel[face], axis=1) - expected
    assert np.abs(err).max() < 5 * noise.std + 1e-6


def test_grid_pattern_puts_one_ray_in_every_psto_cell():
    cfg, psto = LidarConfig(), PSTOConfig()
    rows, cols, valid = project(grid_pattern(cfg), psto)
    assert valid.all()
    counts = np.zeros((psto.rows, psto.cols), int)
    np.add.at(counts, (rows, cols), 1)
    assert (counts == 1).all()


def test_livox_pattern_is_non_repetitive_and_covers_the_field_of_view():
    cfg, psto = LidarConfig(pattern="livox", livox_rays=720), PSTOConfig()
    frames = [livox_pattern(cfg, f) for f in range(10)]
    assert not np.allclose(frames[0], frames[1])
    dirs = np.vstack(frames)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    rows, cols, valid = project(dirs, psto)
    assert valid.mean() > 0.999
    counts = np.zeros((psto.rows, psto.cols), int)
    np.add.at(counts, (rows[valid], cols[valid]), 1)
    assert counts.min() >= 3  # ten frames reach every cell several times


def test_line_of_sight_is_blocked_by_obstacles():
    env = make_env(2, 1, 1.0, seed=0, **{"link.enabled": False})
    env.reset()
    place(
        env, [(0.0, 0.0), (0.0, 3.0), (4.0, 0.0)], [(2.0, 0.0)]
    )  # obstacle between pursuer 0 and the evader
    task = env.task
    seen = task._perception._line_of_sight(
        env.physics.model.ptr, env.physics.data.ptr, task._read_state().pos
    )
    np.testing.assert_array_equal(seen, [False, True])
    place(env, [(0.0, 0.0), (0.0, 3.0), (4.0, 0.0)], [(-5.0, -5.0)])
    seen = task._perception._line_of_sight(
        env.physics.model.ptr, env.physics.data.ptr, task._read_state().pos
    )
    np.testing.assert_array_equal(seen, [True, True])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"pattern": "spiral"}, "LidarConfig.pattern must be 'grid' or 'livox', got 'spiral'"),
        ({"azimuth_rays": 0}, r"azimuth_rays must be an integer in \[1, 100000\], got 0"),
        ({"elev_min_deg": 30.0}, r"elev_max_deg must be a number in \(30, 90\]"),
        ({"dropout": (0.5, 0.2)}, "dropout must be an interval"),
    ],
)
def test_bad_lidar_config(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LidarConfig(**kwargs)
