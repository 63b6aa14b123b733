"""The task's perception pipeline: the PSTO a pursuer sees of a known scene."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.geometry import quat_to_mat, world_to_body
from psto_mj.perception.psto import PSTOConfig, project
from psto_mj.tasks import make_env
from psto_mj.tasks.lidar import LIDAR_OFFSET

# Constant-velocity prediction keeps the expected cells computable by hand.
IDEAL = {"link.enabled": False, "lidar.noise": False, "predictor": "cv"}


def sensor_frame(points, s, i):
    """World points in pursuer i's PSTO frame (body axes, origin at its LiDAR)."""
    origin = s.pos[i] + quat_to_mat(s.quat[i]) @ LIDAR_OFFSET
    return world_to_body(np.atleast_2d(points), origin, s.quat[i])


def teleport(env, xy):
    task, q = env.task, env.physics.data.qpos
    task.arena.place_obstacles(env.physics, np.zeros((0, 2)))
    task.obstacles = np.zeros((0, 2))
    for i, p in enumerate(xy):
        a = task._layout["qpos"][i]
        q[a : a + 7] = (p[0], p[1], 1.0, 1, 0, 0, 0)
        b = task._layout["qvel"][i]
        env.physics.data.qvel[b : b + 6] = 0.0


def test_intent_channel_puts_evader_and_teammate_in_the_projected_cells():
    env = make_env(2, 0, 0.0, seed=0, **IDEAL)
    env.reset()
    teleport(env, [(0.0, 0.0), (0.0, 3.0), (4.0, 0.0)])
    obs = env.step(np.zeros((2, 2))).observation
    s = env.task.state
    cfg = PSTOConfig()
    psto = obs["psto"][0, 1]
    # The evader at rest: all K+1 prediction points coincide, so the cell holds V_e / |p| (k = 0).
    ev_body = sensor_frame(s.pos[2], s, 0)[0]
    r, c, _ = project(ev_body, cfg)
    assert psto[r, c] == pytest.approx(cfg.v_evader / np.linalg.norm(ev_body), rel=1e-4)
    mate_body = sensor_frame(s.pos[1], s, 0)[0]
    r2, c2, _ = project(mate_body, cfg)
    assert psto[r2, c2] == pytest.approx(-cfg.v_teammate / np.linalg.norm(mate_body), rel=1e-4)
    # Azimuth 0 and +90 degrees, and 9 cm below the LiDAR: row 1 (-5..0 degrees), not on the edge.
    assert (r, c, r2, c2) == (1, 60, 1, 90)
    others = np.ones_like(psto, bool)
    others[r, c] = others[r2, c2] = False
    assert np.all(psto[others] == 0.0)
    # Pursuer 1 sees pursuer 0 straight behind-right (-90 deg) and the evader ahead-right.
    assert obs["psto"][1, 1][1, 30] < 0 and obs["psto"][1, 1].max() > 0


def test_moving_teammate_leaves_a_decaying_trail_along_its_velocity():
    env = make_env(2, 0, 0.0, seed=0, **IDEAL)
    env.reset()
    teleport(env, [(0.0, 0.0), (3.0, 3.0), (-4.0, -4.0)])
    for _ in range(15):  # pursuer 1 flies +x at 0.8 m/s (azimuth of its trail decreases)
        obs = env.step(np.array([[0.0, 0.0], [0.8, 0.0]])).observation
    s = env.task.state
    cfg = PSTOConfig()
    est = obs["teammate_est"][0, 1].astype(np.float64)  # what pursuer 0 knows (exact: ideal link)
    traj = est[:3] + est[3:] * (np.arange(cfg.horizon + 1) * cfg.step_dt)[:, None]
    body = sensor_frame(traj, s, 0)
    rows, cols, _ = project(body, cfg)
    values = (
        -cfg.v_teammate / np.linalg.norm(body, axis=1) * cfg.lambda_teammate ** np.arange(cfg.horizon + 1)
    )
    expected = {}
    for r, c, v in zip(rows, cols, values):
        expected[(r, c)] = min(expected.get((r, c), 0.0), v)
    got = obs["psto"][0, 1]
    for (r, c), v in expected.items():
        assert got[r, c] == pytest.approx(v, rel=2e-3)
    assert len({c for _, c in expected}) >= 3


def test_proprio_is_quaternion_body_velocity_rates_and_previous_action():
    env = make_env(1, 0, 1.0, seed=0, perception=False)
    env.reset()
    for _ in range(12):
        obs = env.step(np.array([[0.5, -0.3]])).observation
    s = env.task.state
    p = obs["proprio"][0]
    np.testing.assert_allclose(p[:4], s.quat[0], atol=1e-6)
    np.testing.assert_allclose(p[4:7], quat_to_mat(s.quat[0]).T @ s.vel[0], atol=1e-5)
    np.testing.assert_allclose(p[7:10], s.omega[0], atol=1e-6)
    np.testing.assert_allclose(p[10:], [0.5, -0.3], atol=1e-6)


def test_lossy_link_estimates_stay_close_to_the_truth():
    env = make_env(3, 0, 1.2, seed=0, **{"link.loss": 0.2, "link.latency_mean": 0.2})
    env.reset()
    errors = []
    for _ in range(40):
        obs = env.step(np.full((3, 2), 0.3)).observation
        s = env.task.state
        est = obs["teammate_est"]
        for i in range(3):
            for j in range(3):
                if i != j and np.isfinite(est[i, j]).all():
                    errors.append(np.linalg.norm(est[i, j, :3] - s.pos[j]))
    assert len(errors) > 150
    assert np.sqrt(np.mean(np.square(errors))) < 0.15


def test_without_perception_the_nearest_range_is_the_planar_clearance():
    """The reward's safety term reads min_range; with perception off it is the exact clearance."""
    from psto_mj.tasks.arena import box_clearance

    env = make_env(3, 6, 1.0, seed=2, perception=False)
    env.reset()
    for _ in range(3):
        env.step(np.full((3, 2), 0.5))
    task = env.task
    pos = task.state.pos[:3, :2]
    half, radius = task.config.arena.obstacle_size / 2, task.config.arena.radius
    expected = np.minimum(
        radius - np.linalg.norm(pos, axis=1), box_clearance(pos, task.obstacles, half).min(axis=1)
    )
    np.testing.assert_allclose(task.perception.min_range, expected, atol=1e-9)
    assert np.isfinite(task.perception.min_range).all() and task.reward_terms["safety"] <= 0.0
