"""``psto+sym``: the shipped policy averaged with its left-right reflection is exactly symmetric,
is that average, flies like the policy, and is refused where no reflection is known."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.perception.reflection import reflect_commands, reflect_proprio, reflect_psto
from psto_mj.policies import make_controller, split_speed_suffix
from psto_mj.policies.reflected import Reflected
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env


@pytest.fixture(scope="module")
def sym() -> Reflected:
    return make_controller("psto+sym")


def test_it_flies_the_reflection_of_its_commands_in_the_reflected_world(sym, psto_observation):
    env = make_env(2, 3, 2.0, seed=0)
    sym.reset(env.task.config)
    obs = psto_observation(1)
    mirrored = {"psto": reflect_psto(obs["psto"], sym.psto), "proprio": reflect_proprio(obs["proprio"])}
    here, there = sym.act(obs), sym.act(mirrored)
    np.testing.assert_allclose(there, reflect_commands(here), atol=1e-6)
    # The plain policy is not symmetric; were it, the average would change nothing.
    plain = sym.inner.act(mirrored) - reflect_commands(sym.inner.act(obs))
    assert np.abs(plain).max() > 1e-3
    # A command is the average of the two directions, at the speed limit like the policy's own.
    raw = sym.inner.act_groups(obs)
    mean = 0.5 * (raw + reflect_commands(sym.inner.act_groups(mirrored)))
    np.testing.assert_allclose(sym.act_arrays(obs["psto"], obs["proprio"]), mean, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(here, axis=1), env.task.config.pursuer_max_speed, rtol=1e-6)
    np.testing.assert_allclose(here, sym.inner.flown(mean, env.task.config.pursuer_max_speed), atol=1e-6)


def test_a_symmetric_observation_gives_a_command_straight_ahead_or_back(sym, psto_observation):
    obs = psto_observation(2)
    obs["psto"] = 0.5 * (obs["psto"] + reflect_psto(obs["psto"], sym.psto))
    obs["proprio"][:, [1, 3, 5, 7, 9, 11]] = 0.0
    assert np.abs(sym.act_arrays(obs["psto"], obs["proprio"])[:, 1]).max() < 1e-6


def test_it_chases_and_the_same_seed_flies_the_same_episode(sym, closest_approach):
    d0, closest, outcome = closest_approach(sym)
    assert closest < d0 - 1.0 or outcome == "capture"
    env = make_env(2, 3, 1.0, seed=0, episode_steps=60)
    runs = [run_episode(env, sym, seed=11) for _ in range(2)]
    assert (runs[0].outcome, runs[0].steps, runs[0].episode_return) == (
        runs[1].outcome,
        runs[1].steps,
        runs[1].episode_return,
    )


def test_names_suffixes_and_what_cannot_be_reflected():
    assert split_speed_suffix("runs/a/model_1.pt+full+sym") == ("runs/a/model_1.pt", "+full+sym")
    assert split_speed_suffix("psto+SYM") == ("psto", "+sym")
    full = make_controller("psto+mean+sym")
    assert isinstance(full, Reflected) and full.name == "psto+mean+sym" and not full.inner.full_speed
    with pytest.raises(ValueError, match=r"reads critic; only a policy on psto and proprio"):
        make_controller("teacher+sym")
    with pytest.raises(ValueError, match=r"\+sym applies to a PSTO policy"):
        make_controller("apf+sym")
    with pytest.raises(ValueError, match=r"psto\+sym\+full: put \+sym last \(psto\+full\+sym\)"):
        make_controller("psto+sym+full")


@pytest.fixture(scope="module")
def sym_onnx(tmp_path_factory, sym):
    from psto_mj.policies.learned import LearnedPolicy

    path = sym.inner.export_onnx(tmp_path_factory.mktemp("sym") / "psto_sym.onnx", symmetric=True)
    return path, LearnedPolicy(path)


def test_the_symmetric_onnx_export_is_the_average_in_one_graph(sym, sym_onnx, psto_observation):
    from psto_mj.policies.learned import LearnedPolicy

    path, graph = sym_onnx
    obs = psto_observation(3, n=4)
    here = graph.act_arrays(obs["psto"], obs["proprio"])
    np.testing.assert_allclose(here, sym.act_arrays(obs["psto"], obs["proprio"]), atol=1e-5)
    # Its Beta parameters are the plain observation's, as the plain export's are.
    plain = LearnedPolicy(sym.inner.path, runtime="onnx")
    plain.act_arrays(obs["psto"], obs["proprio"])
    np.testing.assert_allclose(graph.last_distribution, plain.last_distribution, atol=1e-5)
    mirrored = graph.act_arrays(reflect_psto(obs["psto"], graph.psto), reflect_proprio(obs["proprio"]))
    np.testing.assert_allclose(mirrored, reflect_commands(here), atol=1e-5)
    # One row at a time gives what the batch gave: the graph pairs each row with its own reflection.
    np.testing.assert_allclose(graph.act_arrays(obs["psto"][2:3], obs["proprio"][2:3]), here[2:3], atol=1e-6)
    # +sym on it is the file itself (averaging a symmetric policy again changes nothing); the
    # checkpoint's ONNX runtime does not take a symmetric sibling for its own export.
    assert graph.meta["symmetric"] is True and make_controller(f"{path}+sym").name == "psto_sym"
    sibling = path.with_name("psto_policy.pt")
    sibling.write_bytes(sym.inner.path.read_bytes())
    path.replace(sibling.with_suffix(".onnx"))
    onnx_runtime = LearnedPolicy(sibling, runtime="onnx")
    np.testing.assert_allclose(
        onnx_runtime.act_groups(obs), sym.inner.act_groups(obs), atol=1e-5
    )  # the plain actor, exported in memory


def test_the_symmetric_export_refuses_what_has_no_reflection(tmp_path):
    from psto_mj.policies.learned import LearnedPolicy
    from psto_mj.policies.learned import main as export_main

    with pytest.raises(
        ValueError, match=r"a teacher policy reads critic; only a policy on psto and proprio alone"
    ):
        LearnedPolicy(shipped="teacher").export_onnx(tmp_path / "t.onnx", symmetric=True)
    with pytest.raises(SystemExit):
        export_main([str(LearnedPolicy().path), str(tmp_path / "p.pt"), "--sym"])
    assert not (tmp_path / "p.pt").exists() and not (tmp_path / "t.onnx").exists()
