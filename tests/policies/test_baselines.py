"""The paper's MLP baselines: what each one reads (and what it must not), ONNX, training presets."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from psto_mj.policies.baselines import RING_SECTORS, SparseRing
from psto_mj.policies.learned import DEFAULT_BASELINE_CFGS, LearnedPolicy
from psto_mj.tasks import make_env
from psto_mj.tasks.kernels import GLOBAL_STATE_SLICES

S = GLOBAL_STATE_SLICES


def baseline(kind: str, seed: int = 0) -> LearnedPolicy:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(seed, actor_cfg=DEFAULT_BASELINE_CFGS[kind])
    gen = torch.Generator().manual_seed(seed)
    for p in policy.actor.parameters():  # non-trivial weights everywhere
        p.data.normal_(0.0, 0.3, generator=gen)
    return policy


@pytest.fixture(scope="module")
def observation() -> dict[str, np.ndarray]:
    env = make_env(3, 6, 1.0, seed=2)
    ts = env.reset()
    for _ in range(6):
        ts = env.step(np.full((3, 2), 0.4))
    return {k: np.array(v) for k, v in ts.observation.items()}


def changed(policy: LearnedPolicy, obs: dict, key: str, index: tuple, delta: float) -> bool:
    other = {k: v.copy() for k, v in obs.items()}
    other[key][index] += delta
    return bool(np.abs(policy.act(other) - policy.act(obs)).max() > 1e-4)


def test_the_ring_is_the_nearest_return_of_each_15_degree_sector():
    rng = np.random.default_rng(0)
    psto = rng.uniform(0, 10, (3, 2, 6, 120)).astype(np.float32)
    ring = SparseRing(6, 120, 10.0)(torch.from_numpy(psto)).numpy()
    expected = psto[:, 0].reshape(3, 6, RING_SECTORS, 5).max(axis=(1, 3)) / 10.0
    np.testing.assert_allclose(ring, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="sectors"):
        SparseRing(6, 100)


@pytest.mark.parametrize("kind", ["reactive", "velocity"])
def test_a_baseline_reads_no_intent_and_no_obstacle_state(kind, observation):
    """Neither baseline sees the PSTO's intent channel or the obstacles' true boxes; both see
    their LiDAR ring, the evader's and the teammates' positions."""
    policy = baseline(kind)
    psto = observation["psto"]
    assert psto[:, 1].any() and psto[:, 0].any()
    assert not changed(policy, observation, "psto", (slice(None), 1), 0.7)  # the intent channel
    assert not changed(policy, observation, "global_state", (slice(None), S["obstacles"]), 0.2)
    assert not changed(policy, observation, "global_state", (slice(None), S["scalars"].start + 4), 0.5)
    assert changed(policy, observation, "psto", (slice(None), 0, slice(None), slice(0, 5)), 3.0)
    assert changed(policy, observation, "global_state", (slice(None), S["evader"].start), 0.2)
    assert changed(policy, observation, "global_state", (slice(None), S["teammates"].start), 0.2)


def test_only_the_velocity_aware_baseline_sees_the_evaders_and_teammates_velocities(observation):
    evader_vel = (slice(None), slice(S["evader"].start + 2, S["evader"].stop))
    mate_vel = (slice(None), slice(S["teammates"].start + 2, S["teammates"].start + 4))
    reactive, velocity = baseline("reactive"), baseline("velocity")
    assert not changed(reactive, observation, "global_state", evader_vel, 0.5)
    assert not changed(reactive, observation, "global_state", mate_vel, 0.5)
    assert changed(velocity, observation, "global_state", evader_vel, 0.5)
    assert changed(velocity, observation, "global_state", mate_vel, 0.5)


@pytest.mark.parametrize("kind", ["reactive", "velocity"])
def test_a_baseline_round_trips_onnx_is_deterministic_and_within_the_speed_limit(kind, observation, tmp_path):
    policy = baseline(kind, 3)
    action = policy.act(observation)
    assert action.shape == (3, 2) and np.abs(action).max() <= policy.max_speed + 1e-6
    np.testing.assert_array_equal(policy.act(observation), action)
    slim = LearnedPolicy(policy.save(tmp_path / f"{kind}.pt"))
    assert slim.kind == kind
    np.testing.assert_array_equal(slim.act(observation), action)
    onnx = LearnedPolicy(slim.export_onnx(tmp_path / f"{kind}.onnx"))
    assert onnx.kind == kind
    np.testing.assert_allclose(onnx.act(observation), action, atol=1e-5)
    with pytest.raises(ValueError, match="needs global_state"):
        policy.act_arrays(observation["psto"], observation["proprio"])


@pytest.mark.parametrize("kind", ["reactive", "velocity"])
def test_the_baseline_presets_train_on_the_shipped_recipe_with_their_own_actor(kind):
    from psto_mj.training.config import make_config

    cfg, default = make_config(kind), make_config("default")
    rsl = cfg.rsl_rl_cfg(0.8)
    assert rsl["obs_groups"]["actor"] == ["psto", "proprio", "critic"]
    assert rsl["actor"]["class_name"] == "psto_mj.policies.baselines:BaselineActor"
    assert rsl["actor"]["kind"] == kind
    same = {k: v for k, v in vars(default).items() if k not in ("preset", "actor")}
    assert same == {k: v for k, v in vars(cfg).items() if k not in ("preset", "actor")}
