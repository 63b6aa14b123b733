"""The paper's learned baselines: what each one reads (and what it must not), ONNX, training presets."""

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


def test_the_separated_input_ablation_gets_intent_only_as_a_vector(observation):
    """Separated-Input: the LiDAR channel through a CNN, the intent channel not at all, the same
    predicted trajectories as the intent vector."""
    policy = baseline("separated")
    assert observation["intent"].any()
    assert not changed(policy, observation, "psto", (slice(None), 1), 0.7)
    assert not changed(policy, observation, "global_state", (slice(None), slice(None)), 0.3)
    assert changed(policy, observation, "psto", (slice(None), 0, slice(None), slice(0, 5)), 3.0)
    assert changed(policy, observation, "intent", (slice(None), 0), 0.2)  # the evader's "now"
    assert changed(policy, observation, "intent", (slice(None), 23), 0.2)  # the first teammate


def test_open_gets_true_obstacle_and_teammate_states_and_no_lidar(observation):
    policy = baseline("open")
    assert policy.obs_groups == ["critic", "intent"]
    assert not changed(policy, observation, "psto", (slice(None),), 3.0)
    assert changed(policy, observation, "global_state", (slice(None), S["obstacles"].start), 0.2)
    assert changed(policy, observation, "global_state", (slice(None), S["teammates"].start), 0.2)
    assert changed(policy, observation, "intent", (slice(None), 20), 0.2)  # the evader's prediction
    # A masked obstacle slot is not attended to: what it holds does not matter.
    empty = S["obstacles"].start + 3 * 8
    assert observation["global_state"][0, empty + 2] == 0.0
    assert not changed(policy, observation, "global_state", (slice(None), slice(empty, empty + 2)), 0.5)


def test_the_intent_vector_holds_the_psto_predictions_in_body_frame_units_of_r_max():
    from psto_mj.perception.pipeline import intent_vector, intent_vector_dim

    evader = np.zeros((2, 3, 3))
    evader[0, :, 0] = [1.0, 2.0, 3.0]
    evader[1] = np.nan  # pursuer 1 has no evader estimate
    mates = np.full((2, 1, 3, 3), 5.0)
    vec = intent_vector(evader, mates, r_max=10.0, mate_slots=3)
    assert vec.shape == (2, intent_vector_dim(2, 3)) == (2, 28)
    np.testing.assert_allclose(vec[0, :7], [0.1, 0, 0.2, 0, 0.3, 0, 1.0])
    np.testing.assert_allclose(vec[1, :7], 0.0)
    np.testing.assert_allclose(vec[:, 7:14], [[0.5] * 6 + [1.0]] * 2)
    np.testing.assert_allclose(vec[:, 14:], 0.0)  # empty teammate slots
    with pytest.raises(ValueError, match="slots"):
        intent_vector(evader, np.zeros((2, 4, 3, 3)), 10.0, 3)


@pytest.mark.parametrize("kind", ["reactive", "velocity", "separated", "open"])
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
    with pytest.raises(ValueError, match="needs (global_state|intent)"):
        policy.act({k: v for k, v in observation.items() if k not in ("global_state", "intent")})


@pytest.mark.parametrize(
    "kind, groups, model",
    [
        ("reactive", ["psto", "proprio", "critic"], "psto_mj.policies.baselines:BaselineActor"),
        ("velocity", ["psto", "proprio", "critic"], "psto_mj.policies.baselines:BaselineActor"),
        ("separated", ["psto", "proprio", "intent"], "psto_mj.policies.baselines:SeparatedActor"),
        ("open", ["critic", "intent"], "MLPModel"),
    ],
)
def test_the_baseline_presets_train_on_the_shipped_recipe_with_their_own_actor(kind, groups, model):
    from psto_mj.training.config import make_config

    cfg, default = make_config(kind), make_config("default")
    rsl = cfg.rsl_rl_cfg(0.8)
    assert rsl["obs_groups"]["actor"] == groups
    assert rsl["actor"]["class_name"] == model
    same = {k: v for k, v in vars(default).items() if k not in ("preset", "actor")}
    assert same == {k: v for k, v in vars(cfg).items() if k not in ("preset", "actor")}


@pytest.mark.parametrize("kind", ["reactive", "velocity", "separated", "open"])
def test_each_shipped_baseline_loads_by_name_on_the_shipped_budget_and_closes_on_a_slow_evader(
    kind, observation, closest_approach
):
    from psto_mj.policies import make_controller
    from psto_mj.policies.learned import shipped_policy_path

    policy = make_controller(kind)
    assert policy.kind == kind and policy.name == kind
    assert shipped_policy_path(kind).stat().st_size < 2_000_000
    # The same budget as the shipped PSTO policy: 325 iterations, 998,400 agent-steps.
    assert policy.meta["iteration"] == 325 and policy.meta["samples"] == 998_400
    action = policy.act(observation)
    np.testing.assert_array_equal(policy.act(observation), action)
    assert np.abs(action).max() <= policy.max_speed + 1e-6 and policy.max_speed == pytest.approx(0.8)
    d0, closest, outcome = closest_approach(policy)
    assert closest < d0 - 1.0 or outcome == "capture"
