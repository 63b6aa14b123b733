"""The privileged-state teacher: permutation invariance, one network for every team size, ONNX."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from psto_mj.policies.learned import DEFAULT_TEACHER_CFG, LearnedPolicy
from psto_mj.tasks import make_env
from psto_mj.tasks.kernels import GLOBAL_STATE_DIM, GLOBAL_STATE_SLICES

TEAM, OBST = GLOBAL_STATE_SLICES["teammates"], GLOBAL_STATE_SLICES["obstacles"]


def teacher(seed: int = 0) -> LearnedPolicy:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(seed, actor_cfg=DEFAULT_TEACHER_CFG)
    # Non-trivial weights everywhere, so that invariance is not an accident of a zero head.
    gen = torch.Generator().manual_seed(seed)
    for p in policy.actor.parameters():
        p.data.normal_(0.0, 0.3, generator=gen)
    return policy


def global_state(pursuers: int, obstacles: int, steps: int = 5) -> np.ndarray:
    env = make_env(pursuers, obstacles, 1.0, seed=4, perception=False)
    ts = env.reset()
    for _ in range(steps):
        ts = env.step(np.full((pursuers, 2), 0.4))
    return np.asarray(ts.observation["global_state"], np.float32)


def permute_slots(
    x: np.ndarray, part: slice, width: int, filled: int, rng: np.random.Generator
) -> np.ndarray:
    out = x.copy()
    slots = out[:, part].reshape(len(out), -1, width)
    slots[:, :filled] = slots[:, rng.permutation(filled)]
    out[:, part] = slots.reshape(len(out), -1)
    return out


def test_shuffling_teammates_or_obstacles_leaves_the_action_unchanged():
    policy, rng = teacher(), np.random.default_rng(0)
    x = global_state(4, 7)
    base = policy.act_state(x)
    for _ in range(5):
        np.testing.assert_allclose(policy.act_state(permute_slots(x, TEAM, 5, 3, rng)), base, atol=1e-5)
        np.testing.assert_allclose(policy.act_state(permute_slots(x, OBST, 3, 7, rng)), base, atol=1e-5)
    # ... while the teammates and obstacles do matter: moving one changes the action.
    moved = x.copy()
    moved[:, TEAM.start] += 0.3
    assert np.abs(policy.act_state(moved) - base).max() > 1e-3
    moved = x.copy()
    moved[:, OBST.start] += 0.3
    assert np.abs(policy.act_state(moved) - base).max() > 1e-3


@pytest.mark.parametrize("pursuers", [1, 2, 3, 4])
def test_one_network_serves_every_team_size_within_the_speed_limit(pursuers):
    policy = teacher(1)
    x = global_state(pursuers, 3, steps=1)
    assert x.shape == (pursuers, GLOBAL_STATE_DIM)
    action = policy.act({"global_state": x})
    assert action.shape == (pursuers, 2) and np.isfinite(action).all()
    assert np.abs(action).max() <= policy.max_speed + 1e-6


def test_teacher_onnx_equals_torch_and_round_trips_its_kind(tmp_path):
    policy = teacher(2)
    x = np.concatenate([global_state(3, 5), global_state(2, 0)])
    onnx_policy = LearnedPolicy(policy.export_onnx(tmp_path / "teacher.onnx"))
    assert onnx_policy.kind == "teacher"
    np.testing.assert_allclose(onnx_policy.act_state(x), policy.act_state(x), atol=1e-5)
    slim = LearnedPolicy(policy.save(tmp_path / "teacher.pt"))
    np.testing.assert_array_equal(slim.act_state(x), policy.act_state(x))
    with pytest.raises(ValueError, match="acts on global_state"):
        policy.act_arrays(np.zeros((1, 2, 6, 120)), np.zeros((1, 12)))


def test_the_shipped_teacher_is_a_named_controller_that_catches_a_slow_evader():
    from psto_mj.policies import controller_names, make_controller
    from psto_mj.policies.rollout import run_episode

    assert "teacher" in controller_names()
    policy = make_controller("teacher")
    assert policy.kind == "teacher" and policy.name == "teacher"
    x = global_state(3, 4)
    np.testing.assert_array_equal(policy.act_state(x), policy.act_state(x.copy()))  # deterministic
    assert np.abs(policy.act_state(x)).max() <= policy.max_speed + 1e-6
    # The trained network pursues: a 0.6 m/s evader in an open arena is caught (seeded layout).
    env = make_env(2, 0, 0.6, seed=3, perception=False)
    result = run_episode(env, policy)
    assert result.outcome == "capture", result


def test_onboard_state_is_the_global_state_exactly_when_the_estimates_are_exact():
    """With perception off every estimate is the true state: the onboard rows equal global_state.
    With estimates that differ, the rows carry them; a lost evader is held where last known."""
    from psto_mj.policies.teacher import onboard_state

    env = make_env(3, 4, 1.0, seed=4, perception=False)
    ts = env.reset()
    for _ in range(4):
        ts = env.step(np.full((3, 2), 0.4))
    obs = ts.observation
    radius = env.task.config.arena.radius
    held = np.full((3, 6), np.nan)
    exact = onboard_state(obs["global_state"], obs["teammate_est"], obs["evader_est"], held, radius)
    np.testing.assert_allclose(exact, obs["global_state"], atol=1e-6)

    team = np.array(obs["teammate_est"], np.float64)
    evader = np.array(obs["evader_est"], np.float64)
    evader[1, :6] += [0.9, -0.45, 0.0, 0.3, 0.0, 0.0]  # pursuer 1 believes the evader elsewhere
    team[0, 2] = np.nan  # pursuer 0 has heard nothing of teammate 2
    rows = onboard_state(obs["global_state"], team, evader, held, radius)
    ev = GLOBAL_STATE_SLICES["evader"]
    np.testing.assert_allclose(rows[1, ev] - exact[1, ev], [0.1, -0.05, 0.3, 0.0], atol=1e-6)
    np.testing.assert_array_equal(rows[0, ev], exact[0, ev])
    slots = rows[:, TEAM].reshape(3, -1, 5)
    assert slots[0, 0, 4] == 1.0 and slots[0, 1].tolist() == [0.0] * 5  # teammate 2 masked out
    lost = evader.copy()
    lost[1, :6], lost[1, 6] = np.nan, 0.0
    again = onboard_state(obs["global_state"], team, lost, held, radius)
    np.testing.assert_array_equal(again[1, ev], rows[1, ev])  # held at the last estimate


def test_the_onboard_teacher_is_a_named_controller():
    from psto_mj.policies import make_controller
    from psto_mj.policies.rollout import run_episode

    controller = make_controller("teacher-onboard")
    env = make_env(2, 3, 0.5, seed=1, episode_steps=30)
    result = run_episode(env, controller, seed=3)
    assert controller.name == "teacher-onboard" and result.steps <= 30
    again = run_episode(env, make_controller("teacher-onboard"), seed=3)
    assert (again.outcome, again.steps) == (result.outcome, result.steps)
    assert again.episode_return == result.episode_return


PROXIMITY_CFG = {**DEFAULT_TEACHER_CFG, "proximity": 0.06}


def test_the_contact_features_keep_the_teacher_permutation_invariant_and_widen_its_input():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        near = LearnedPolicy.untrained(0, actor_cfg=PROXIMITY_CFG)
    plain = teacher(0)
    # One more input per teammate and obstacle, three more in the head (wall, wall x normal).
    net, base_net = near.actor.mlp, plain.actor.mlp
    assert net.mates[0].in_features == base_net.mates[0].in_features + 1
    assert net.obstacles[0].in_features == base_net.obstacles[0].in_features + 1
    assert net.head[0].in_features == base_net.head[0].in_features + 3
    rng = np.random.default_rng(1)
    x = global_state(4, 7)
    base = near.act_state(x)
    np.testing.assert_allclose(near.act_state(permute_slots(x, TEAM, 5, 3, rng)), base, atol=1e-5)
    np.testing.assert_allclose(near.act_state(permute_slots(x, OBST, 3, 7, rng)), base, atol=1e-5)


def test_the_wall_feature_is_one_at_the_wall_and_vanishes_a_few_scales_inside():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        net = LearnedPolicy.untrained(0, actor_cfg=PROXIMITY_CFG).actor.mlp
    x = torch.zeros(2, GLOBAL_STATE_DIM)
    wall = GLOBAL_STATE_SLICES["scalars"].start
    own = GLOBAL_STATE_SLICES["own"].start
    x[:, own : own + 2] = torch.tensor([[0.0, 1.0], [0.6, 0.0]])  # at the wall; 0.4 radii inside
    x[:, wall] = torch.tensor([0.0, 0.4])
    features = net.features(x)[:, -3:].detach()
    np.testing.assert_allclose(features[0].numpy(), [1.0, 0.0, 1.0], atol=1e-6)  # outward normal +y
    np.testing.assert_allclose(features[1].numpy(), np.exp(-0.4 / 0.06) * np.array([1, 1, 0]), atol=1e-6)
