"""The composer pursuit task: observations, outcomes, determinism, flight under the env API."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env
from psto_mj.tasks.pursuit import GLOBAL_STATE_DIM


def fast_env(n=2, obstacles=3, speed=1.0, seed=0, **overrides):
    overrides.setdefault("perception", False)
    return make_env(n, obstacles, speed, seed=seed, **overrides)


def test_observation_keys_shapes_and_dtypes():
    env = make_env(3, 4, 1.2, seed=1)
    obs = env.reset().observation
    expected = {
        "psto": (3, 2, 6, 120), "proprio": (3, 12), "pursuer_pos": (3, 3), "pursuer_vel": (3, 3),
        "evader_pos": (3,), "evader_vel": (3,), "global_state": (3, GLOBAL_STATE_DIM),
        "teammate_est": (3, 3, 6), "evader_est": (3, 7), "intent": (3, 92),
    }  # fmt: skip
    assert {k: v.shape for k, v in obs.items()} == expected
    assert obs["psto"].dtype == np.float32 and obs["proprio"].dtype == np.float32
    spec = env.action_spec()
    assert spec.shape == (3, 2) and spec.maximum.max() == pytest.approx(0.8)
    # Everyone starts level, at the flight altitude, facing +x, the team 3.5 m behind the evader.
    np.testing.assert_allclose(obs["proprio"][:, :4], np.tile([1, 0, 0, 0], (3, 1)), atol=1e-6)
    np.testing.assert_allclose(obs["pursuer_pos"][:, 2], 1.0, atol=1e-6)
    np.testing.assert_allclose(obs["evader_pos"][0] - obs["pursuer_pos"][:, 0], 3.5, atol=1e-6)
    np.testing.assert_allclose(np.diff(obs["pursuer_pos"][:, 1]), 1.6, atol=1e-6)
    assert obs["psto"][:, 0].max() > 0  # the LiDAR sees the wall or obstacles
    assert env.physics.timestep() == pytest.approx(0.005)
    assert env.control_timestep() == pytest.approx(0.1)


def test_same_seed_same_episode():
    def trajectory(seed):
        env = make_env(2, 6, 1.4, seed=seed)
        ctl = make_controller("janosov")
        rows = []
        result = run_episode(env, ctl, callback=lambda e, ts, a: rows.append(e.task.state.pos.copy()))
        return result, np.array(rows)

    (r1, t1), (r2, t2), (_, t3) = trajectory(7), trajectory(7), trajectory(8)
    assert (r1.outcome, r1.steps) == (r2.outcome, r2.steps)
    np.testing.assert_array_equal(t1, t2)
    assert t1.shape != t3.shape or not np.array_equal(t1, t3)


def test_reseeding_reproduces_an_episode_after_others():
    env = fast_env(2, 3, 1.2)
    ctl = make_controller("janosov")
    first = run_episode(env, ctl, seed=123)
    run_episode(env, ctl, seed=5)
    again = run_episode(env, ctl, seed=123)
    assert (first.outcome, first.steps, first.episode_return) == (
        again.outcome,
        again.steps,
        again.episode_return,
    )


def test_capture_is_reported():
    env = fast_env(2, 0, 0.0)  # a motionless evader
    result = run_episode(env, make_controller("janosov"), seed=0)
    assert result.outcome == "capture"
    assert env.task.get_discount(env.physics) == 0.0
    assert 20 < result.steps < 120  # 3.5 m - 1.4 m at 0.8 m/s is ~27 steps; evader flees at 0 m/s
    assert result.episode_return > 0


def test_collision_with_the_wall_is_reported():
    env = fast_env(1, 0, 0.0)
    env.reset()
    for _ in range(400):  # full speed towards -x, into the wall
        ts = env.step(np.array([[-0.8, 0.0]]))
        if ts.last():
            break
    assert env.task.outcome == "collision"
    assert env.task.collided_with and "wall" in env.task.collided_with[0]


def test_collision_between_teammates_is_reported():
    env = fast_env(2, 0, 0.0, spawn_spread=0.8)
    env.reset()
    for _ in range(100):  # towards each other (pursuer 0 is on the -y side)
        ts = env.step(np.array([[0.0, 0.8], [0.0, -0.8]]))
        if ts.last():
            break
    assert env.task.outcome == "collision"
    assert any("pursuer" in c for c in env.task.collided_with)


def test_escape_is_reported():
    env = fast_env(1, 0, 1.0)
    env.reset()
    task = env.task
    qadr = task._layout["qpos"][-1]
    env.physics.data.qpos[qadr : qadr + 2] = (9.3, 0.0)  # the evader passes through the wall
    env.step(np.zeros((1, 2)))
    assert task.outcome == "escape"


def test_timeout_is_reported_and_bootstraps():
    env = fast_env(2, 3, 1.0, episode_steps=5)
    result = run_episode(env, make_controller("hover"), seed=0)
    assert result.outcome == "timeout" and result.steps == 5
    assert env.task.get_discount(env.physics) == 1.0


def test_divergence_ends_with_error_outcome():
    env = fast_env(1, 0, 1.0)
    env.reset()
    env.physics.data.qvel[:] = np.nan
    ts = env.step(np.zeros((1, 2)))
    assert env.task.outcome == "error" and ts.last()
    assert np.isfinite(ts.reward)


def test_zero_command_holds_position_and_fast_command_is_clipped():
    env = fast_env(2, 0, 0.0)
    start = env.reset().observation["pursuer_pos"].copy()
    for _ in range(30):
        obs = env.step(np.zeros((2, 2))).observation
    assert np.linalg.norm(obs["pursuer_pos"] - start, axis=1).max() < 0.15
    speeds = []
    env.reset()
    for _ in range(30):
        ts = env.step(np.array([[5.0, 0.0], [0.0, -5.0]]))
        speeds.append(np.linalg.norm(ts.observation["pursuer_vel"][:, :2], axis=1))
        if ts.last():
            break
    speeds = np.array(speeds)
    assert speeds.max() < 0.8 * 1.1
    assert speeds[-5:].min() > 0.7
    np.testing.assert_allclose(ts.observation["proprio"][:, 10:], [[0.8, 0.0], [0.0, -0.8]], atol=1e-6)


def test_full_speed_flies_slow_commands_at_the_limit_in_their_direction():
    env = fast_env(2, 0, 0.0, full_speed=True)
    env.reset()
    for _ in range(30):
        ts = env.step(np.array([[0.2, 0.0], [0.0, -0.3]]))
    speeds = np.linalg.norm(ts.observation["pursuer_vel"][:, :2], axis=1)
    assert speeds.min() > 0.7 and speeds.max() < 0.8 * 1.1
    np.testing.assert_allclose(ts.observation["proprio"][:, 10:], [[0.8, 0.0], [0.0, -0.8]], atol=1e-6)
    # A command too slow to have a direction is only clipped: the drones hover.
    start = env.reset().observation["pursuer_pos"].copy()
    for _ in range(30):
        obs = env.step(np.full((2, 2), 0.01)).observation
    assert np.linalg.norm(obs["pursuer_pos"] - start, axis=1).max() < 0.15


def test_saturated_and_invalid_commands_do_not_produce_nan():
    env = make_env(3, 9, 2.0, seed=2)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(60):
        action = rng.choice([1e9, -1e9, np.nan, np.inf, -np.inf, 0.3], size=(3, 2))
        ts = env.step(action)
        assert all(
            np.isfinite(v).all()
            for key, v in ts.observation.items()
            if key not in ("teammate_est", "evader_est")
        )
        assert env.task.outcome != "error"
        if ts.last():
            env.reset()


def test_wrong_action_shape_is_an_error():
    env = fast_env(2)
    env.reset()
    with pytest.raises(ValueError, match=r"action must have shape \(2, 2\)"):
        env.step(np.zeros(3))


def test_domain_randomisation_changes_airframes_and_still_flies():
    env = fast_env(2, 0, 0.0, randomization={"enabled": True})
    masses = []
    for _ in range(3):
        start = env.reset().observation["pursuer_pos"].copy()
        masses.append(env.physics.model.body_mass[env.task._layout["body"]].copy())
        for _ in range(20):
            obs = env.step(np.zeros((2, 2))).observation
        # Up to 20 % thrust-to-weight error that the controller does not know about at first.
        assert np.abs(obs["pursuer_pos"][:, 2] - 1.0).max() < 0.25
        assert np.linalg.norm(obs["pursuer_pos"][:, :2] - start[:, :2], axis=1).max() < 0.3
    masses = np.array(masses)
    assert np.ptp(masses, axis=0).min() > 0  # every drone's mass changed between episodes
    assert np.all((masses > 1.325 * 0.9 - 1e-9) & (masses < 1.325 * 1.1 + 1e-9))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"num_pursuers": 7}, r"num_pursuers must be an integer in \[1, 4\], got 7"),
        ({"num_pursuers": 0}, r"num_pursuers must be an integer in \[1, 4\], got 0"),
        ({"num_obstacles": 12}, r"num_obstacles must be an integer in \[0, 9\], got 12"),
        ({"evader_speed": -1.0}, r"TaskConfig.evader_speed must be a number in \[0, 2.5\], got -1.0"),
        ({"evader_speed": 3.0}, r"TaskConfig.evader_speed must be a number in \[0, 2.5\], got 3.0"),
        ({"full_speed": "yes"}, r"TaskConfig.full_speed must be true or false, got 'yes'"),
        ({"bogus": 1}, r"unknown TaskConfig option 'bogus'"),
        ({"reward": {"w_tim": 1}}, r"unknown RewardConfig option 'w_tim'.*w_time"),
    ],
)
def test_bad_configuration_names_value_and_range(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_env(**kwargs)


def test_unknown_controller_lists_the_choices():
    names = "angelani, apf, hover, janosov, lookahead, pincer, psto"
    with pytest.raises(ValueError, match=f"unknown controller 'pacman'.*{names}.*checkpoint"):
        make_controller("pacman")
