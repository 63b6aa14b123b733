"""The shipped learned policy: it loads by name, is small, flies within the limit, chases, and
its ONNX export gives the torch actor's actions."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.learned import LearnedPolicy, shipped_policy_path
from psto_mj.tasks import make_env


@pytest.fixture(scope="module")
def shipped() -> LearnedPolicy:
    return make_controller("psto")


def test_shipped_policy_is_small_and_records_its_provenance(shipped):
    assert shipped_policy_path().stat().st_size < 2_000_000
    assert shipped.meta["iteration"] == 325 and shipped.meta["samples"] == 998_400
    assert shipped.psto.rows == 6 and shipped.psto.cols == 120 and shipped.max_speed == pytest.approx(0.8)


def test_shipped_policy_is_deterministic_and_within_the_speed_limit(shipped):
    env = make_env(2, 3, 1.0, seed=11)
    shipped.reset(env.task.config)
    ts = env.reset()
    for _ in range(20):
        a = shipped.act(ts.observation)
        np.testing.assert_array_equal(a, shipped.act(ts.observation))
        assert a.shape == (2, 2) and np.isfinite(a).all()
        assert np.abs(a).max() <= 0.8 + 1e-6
        ts = env.step(a)


def test_shipped_policy_closes_on_a_slow_evader(shipped, closest_approach):
    # An untrained actor and the hover controller stay at the initial 3.6 m on this episode.
    d0, closest, outcome = closest_approach(shipped)
    assert closest < d0 - 1.0 or outcome == "capture"


def test_shipped_policy_onnx_export_matches_torch(shipped, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        onnx = LearnedPolicy(shipped.export_onnx(tmp_path / "psto.onnx"))
    assert onnx.meta["iteration"] == 325
    rng = np.random.default_rng(0)
    psto = rng.uniform(0, 10, (8, 2, 6, 120)).astype(np.float32)
    psto[:, 1] = rng.uniform(0, 2, (8, 6, 120))
    proprio = rng.normal(size=(8, 12)).astype(np.float32)
    np.testing.assert_allclose(onnx.act_arrays(psto, proprio), shipped.act_arrays(psto, proprio), atol=1e-5)
