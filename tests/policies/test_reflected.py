"""The reflection average (``+sym``, what the shipped ``psto`` flies): a PSTO policy averaged with
its left-right reflection is exactly symmetric, is that average, flies like the network, survives
a save and an ONNX export, and is refused where no reflection is known; ``+plain`` is the network."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.perception.reflection import reflect_commands, reflect_proprio, reflect_psto
from psto_mj.policies import make_controller, split_speed_suffix
from psto_mj.policies.learned import LearnedPolicy
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env


@pytest.fixture(scope="module")
def sym() -> LearnedPolicy:
    return make_controller("psto")


@pytest.fixture(scope="module")
def plain() -> LearnedPolicy:
    return make_controller("psto+plain")


def test_the_shipped_policy_is_the_reflection_average_of_its_network(sym, plain):
    assert sym.symmetric and sym.full_speed and sym.name == "psto"
    assert not plain.symmetric and plain.full_speed and plain.name == "psto+plain"
    assert make_controller("psto+sym").symmetric and make_controller("psto-1v1").symmetric


def test_it_flies_the_reflection_of_its_commands_in_the_reflected_world(sym, plain, psto_observation):
    env = make_env(2, 3, 2.0, seed=0)
    sym.reset(env.task.config)
    plain.reset(env.task.config)
    obs = psto_observation(1)
    mirrored = {"psto": reflect_psto(obs["psto"], sym.psto), "proprio": reflect_proprio(obs["proprio"])}
    here, there = sym.act(obs), sym.act(mirrored)
    np.testing.assert_allclose(there, reflect_commands(here), atol=1e-6)
    # The network alone is not symmetric; were it, the average would change nothing.
    assert np.abs(plain.act(mirrored) - reflect_commands(plain.act(obs))).max() > 1e-3
    # A command is the average of the two directions, at the speed limit like the network's own.
    mean = 0.5 * (plain.act_groups(obs) + reflect_commands(plain.act_groups(mirrored)))
    np.testing.assert_allclose(sym.act_arrays(obs["psto"], obs["proprio"]), mean, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(here, axis=1), env.task.config.pursuer_max_speed, rtol=1e-6)
    np.testing.assert_allclose(here, plain.flown(mean, env.task.config.pursuer_max_speed), atol=1e-6)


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
    assert split_speed_suffix("psto+mean+Plain") == ("psto", "+mean+plain")
    mean = make_controller("psto+mean+sym")
    assert mean.name == "psto+mean+sym" and mean.symmetric and not mean.full_speed
    with pytest.raises(ValueError, match=r"reads critic; only a policy on psto and proprio"):
        make_controller("teacher+sym")
    with pytest.raises(ValueError, match=r"\+sym applies to a PSTO policy"):
        make_controller("apf+sym")
    with pytest.raises(ValueError, match=r"\+plain applies to a PSTO policy"):
        make_controller("janosov+plain")
    with pytest.raises(ValueError, match=r"psto\+sym\+full: put \+sym last \(psto\+full\+sym\)"):
        make_controller("psto+sym+full")
    with pytest.raises(ValueError, match=r"psto\+plain\+mean: put \+plain last \(psto\+mean\+plain\)"):
        make_controller("psto+plain+mean")
    # Two suffixes of one kind contradict or repeat each other: refused, not "the last one wins".
    for key, pair in (("psto+plain+sym", r"\+plain and \+sym"), ("psto+full+MEAN", r"\+full and \+mean")):
        with pytest.raises(ValueError, match=rf"{pair} set the same thing"):
            make_controller(key)
    with pytest.raises(ValueError, match=r"\+sym and \+sym set the same thing; give one of \+sym, \+plain"):
        make_controller("psto+full+sym+sym")


def test_the_setting_survives_a_save_and_the_export_cli_sets_it(sym, tmp_path):
    from psto_mj.policies.learned import main as export_main

    assert LearnedPolicy(sym.save(tmp_path / "a.pt")).symmetric
    export_main([str(sym.path), str(tmp_path / "b.pt"), "--plain"])
    assert not LearnedPolicy(tmp_path / "b.pt").symmetric and LearnedPolicy(tmp_path / "b.pt").full_speed
    export_main([str(tmp_path / "b.pt"), str(tmp_path / "c.pt"), "--sym"])
    assert LearnedPolicy(tmp_path / "c.pt").symmetric
    export_main([str(tmp_path / "b.pt"), str(tmp_path / "d.pt")])  # as the source says
    assert not LearnedPolicy(tmp_path / "d.pt").symmetric


@pytest.fixture(scope="module")
def sym_onnx(tmp_path_factory, plain):
    path = plain.export_onnx(tmp_path_factory.mktemp("sym") / "psto_sym.onnx", symmetric=True)
    return path, LearnedPolicy(path)


def test_the_symmetric_onnx_export_is_the_average_in_one_graph(sym, plain, sym_onnx, psto_observation):
    path, graph = sym_onnx
    obs = psto_observation(3, n=4)
    here = graph.act_arrays(obs["psto"], obs["proprio"])
    np.testing.assert_allclose(here, sym.act_arrays(obs["psto"], obs["proprio"]), atol=1e-5)
    # Its Beta parameters are the plain observation's, as the plain export's are, and so are the
    # numpy average's on ONNX Runtime.
    plain_onnx = LearnedPolicy(plain.path, runtime="onnx", symmetric=False)
    plain_onnx.act_arrays(obs["psto"], obs["proprio"])
    np.testing.assert_allclose(graph.last_distribution, plain_onnx.last_distribution, atol=1e-5)
    plain_onnx.symmetric = True
    np.testing.assert_allclose(plain_onnx.act_arrays(obs["psto"], obs["proprio"]), here, atol=1e-5)
    np.testing.assert_allclose(plain_onnx.last_distribution, graph.last_distribution, atol=1e-5)
    mirrored = graph.act_arrays(reflect_psto(obs["psto"], graph.psto), reflect_proprio(obs["proprio"]))
    np.testing.assert_allclose(mirrored, reflect_commands(here), atol=1e-5)
    # One row at a time gives what the batch gave: the graph pairs each row with its own reflection.
    np.testing.assert_allclose(graph.act_arrays(obs["psto"][2:3], obs["proprio"][2:3]), here[2:3], atol=1e-6)
    # +sym on it averages nothing twice; +plain cannot undo what its graph does.
    assert graph.meta["symmetric"] is True and graph.symmetric
    np.testing.assert_allclose(make_controller(f"{path}+sym").act_groups(obs), here, atol=1e-6)
    with pytest.raises(ValueError, match=r"is a symmetric ONNX export .*fly the checkpoint it came from"):
        make_controller(f"{path}+plain")


def test_a_checkpoint_on_onnx_runtime_takes_its_sibling_only_with_its_own_setting(
    sym, plain, sym_onnx, tmp_path, psto_observation
):
    path, _ = sym_onnx
    obs = psto_observation(4, n=3)
    sibling = tmp_path / "psto_policy.pt"
    sibling.write_bytes(sym.path.read_bytes())
    sibling.with_suffix(".onnx").write_bytes(path.read_bytes())
    for setting, reference in ((True, sym), (False, plain)):
        fast = LearnedPolicy(sibling, runtime="onnx", symmetric=setting)
        np.testing.assert_allclose(fast.act_groups(obs), reference.act_groups(obs), atol=1e-5)
        fast.symmetric = not setting  # a checkpoint can switch, whatever graph it runs
        np.testing.assert_allclose(
            fast.act_groups(obs), (plain if setting else sym).act_groups(obs), atol=1e-5
        )


def test_the_symmetric_export_refuses_what_has_no_reflection(tmp_path):
    from psto_mj.policies.learned import main as export_main

    with pytest.raises(
        ValueError, match=r"a teacher policy reads critic; only a policy on psto and proprio alone"
    ):
        LearnedPolicy(shipped="teacher").export_onnx(tmp_path / "t.onnx", symmetric=True)
    with pytest.raises(SystemExit):
        export_main([str(LearnedPolicy(shipped="teacher").path), str(tmp_path / "p.pt"), "--sym"])
    assert not (tmp_path / "p.pt").exists() and not (tmp_path / "t.onnx").exists()
