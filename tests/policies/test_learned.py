"""The shipped learned policy: it loads by name, is small, flies within the limit, chases, and
its ONNX export gives the torch actor's actions."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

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
    # Two DAgger rounds from the full-speed teacher's student, labelled by the shipped teacher at
    # full speed where two pursuers fly and by the lookahead planner where three or four do; one
    # PPO iteration (the critic's warm-up) after them. It flies at full speed.
    assert shipped.meta["iteration"] == 1 and shipped.meta["samples"] == 3072
    planner = "lookahead@checkpoints/teacher_lookahead_m2/lookahead.json"
    assert shipped.meta["demonstrator"] == {
        "controller": "checkpoints/teacher_tuned/model_1.pt+full",
        "dagger_rounds": 2,
        "init_actor": "checkpoints/student_tfull/model_1.pt",
        "stage_controllers": ["", "", planner, planner],
    }
    assert shipped.full_speed and shipped.meta["full_speed"]
    assert shipped.task_overrides["guard"]["enabled"]  # it trained behind the collision guard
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


def test_the_shipped_student_flies_its_own_directions_at_the_limit(shipped):
    """Its file says full speed: ``psto`` (and ``psto-full``) fly the directions of ``psto+mean``,
    the actor's mean command, at the speed limit."""
    mean, full = make_controller("psto+mean"), make_controller("psto-full")
    assert shipped.full_speed and full.full_speed and not mean.full_speed
    assert (
        mean.name == "psto+mean"
        and full.name == "psto-full"
        and full.task_overrides == shipped.task_overrides
    )
    env = make_env(2, 3, 1.0, seed=11)
    for p in (shipped, mean, full):
        p.reset(env.task.config)
    ts = env.reset()
    slower = 0
    for _ in range(20):
        a, b = mean.act(ts.observation), shipped.act(ts.observation)
        np.testing.assert_array_equal(full.act(ts.observation), b)
        speed = np.linalg.norm(a, axis=1)
        np.testing.assert_allclose(np.linalg.norm(b, axis=1)[speed > 0.08], 0.8, rtol=1e-9)
        cos = np.sum(a * b, axis=1) / np.maximum(np.linalg.norm(b, axis=1) * speed, 1e-12)
        np.testing.assert_allclose(cos[speed > 0.08], 1.0, atol=1e-9)
        slower += int((speed < 0.75).sum())
        ts = env.step(b)
    assert slower > 0  # the student's own commands are slower than the limit on some steps


def test_any_learned_controller_flies_at_full_speed_with_the_suffix():
    teacher = make_controller("teacher+full")
    assert teacher.name == "teacher+full" and teacher.full_speed and teacher.kind == "teacher"
    assert not make_controller("teacher").full_speed
    with pytest.raises(ValueError, match=r"\+full applies to a learned policy"):
        make_controller("pincer+full")


def test_a_policy_file_carries_its_full_speed_setting_through_slimming_and_onnx(shipped, tmp_path):
    """``python -m psto_mj.policies.learned CKPT OUT --full-speed`` writes a policy that flies at the
    limit wherever it is loaded (.pt or .onnx); ``+mean`` and ``full_speed=False`` fly its mean."""
    from psto_mj.policies.learned import main

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([str(shipped_policy_path()), str(tmp_path / "full.pt"), "--full-speed"]) == 0
        assert main([str(tmp_path / "full.pt"), str(tmp_path / "full.onnx")]) == 0
        assert main([str(tmp_path / "full.pt"), str(tmp_path / "mean.pt"), "--mean-speed"]) == 0
    full, onnx, mean = (LearnedPolicy(tmp_path / f) for f in ("full.pt", "full.onnx", "mean.pt"))
    assert full.full_speed and onnx.full_speed and not mean.full_speed
    assert not LearnedPolicy(tmp_path / "full.pt", full_speed=False).full_speed
    plain = make_controller(f"{tmp_path / 'full.pt'}+mean")
    assert plain.name == "full+mean" and not plain.full_speed
    env = make_env(2, 3, 1.0, seed=11)
    for p in (full, onnx, mean):
        p.reset(env.task.config)
    ts = env.reset()
    for _ in range(10):
        a, b, c = full.act(ts.observation), onnx.act(ts.observation), mean.act(ts.observation)
        np.testing.assert_allclose(b, a, atol=1e-5)
        moving = np.linalg.norm(c, axis=1) > 0.08
        np.testing.assert_allclose(np.linalg.norm(a, axis=1)[moving], 0.8, rtol=1e-6)
        np.testing.assert_array_equal(
            c, full.act_groups({"psto": ts.observation["psto"], "proprio": ts.observation["proprio"]})
        )
        ts = env.step(a)
    with pytest.raises(SystemExit):
        main([str(tmp_path / "full.pt"), str(tmp_path / "x.pt"), "--full-speed", "--mean-speed"])


def test_shipped_policy_closes_on_a_slow_evader(shipped, closest_approach):
    # An untrained actor and the hover controller stay at the initial 3.6 m on this episode.
    d0, closest, outcome = closest_approach(shipped)
    assert closest < d0 - 1.0 or outcome == "capture"


def test_shipped_policy_onnx_export_matches_torch(shipped, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        onnx = LearnedPolicy(shipped.export_onnx(tmp_path / "psto.onnx"))
    assert onnx.meta["iteration"] == 1 and onnx.meta["demonstrator"] == shipped.meta["demonstrator"]
    assert onnx.full_speed
    rng = np.random.default_rng(0)
    psto = rng.uniform(0, 10, (8, 2, 6, 120)).astype(np.float32)
    psto[:, 1] = rng.uniform(0, 2, (8, 6, 120))
    proprio = rng.normal(size=(8, 12)).astype(np.float32)
    np.testing.assert_allclose(onnx.act_arrays(psto, proprio), shipped.act_arrays(psto, proprio), atol=1e-5)


def _inputs(n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    psto = rng.uniform(0, 10, (n, 2, 6, 120)).astype(np.float32)
    psto[:, 1] = rng.uniform(-2, 2, (n, 6, 120))
    return psto, rng.normal(size=(n, 12)).astype(np.float32)


def test_onnx_runtime_acts_and_reports_the_beta_parameters_as_torch_does(shipped):
    from psto_mj.sim2real.ood import BetaProbe

    fast = LearnedPolicy(runtime="onnx")
    assert fast._session is not None and fast.actor is not None  # the torch actor stays, for saving
    psto, proprio = _inputs()
    probes = BetaProbe(shipped), BetaProbe(fast)
    assert all(p.available for p in probes)
    np.testing.assert_allclose(fast.act_arrays(psto, proprio), shipped.act_arrays(psto, proprio), atol=1e-5)
    (a_onnx, b_onnx), (a_torch, b_torch) = probes[1].params(), probes[0].params()
    np.testing.assert_allclose(a_onnx, a_torch, rtol=1e-4)
    np.testing.assert_allclose(b_onnx, b_torch, rtol=1e-4)
    assert (a_torch >= 1).all() and (b_torch >= 1).all()  # softplus(raw) + 1


def test_controllers_by_name_act_through_the_runtime_asked_for(shipped):
    """``make_controller(name, runtime)`` (``psto_mj.evaluate --runtime``): the named learned
    controllers on ONNX Runtime fly torch's commands; a heuristic ignores it; a bad one is refused."""
    from psto_mj.policies import make_controller

    psto, proprio = _inputs()
    for name in ("psto", "psto+plain", "psto+mean+sym"):
        fast, slow = make_controller(name, "onnx"), make_controller(name)
        assert fast._session is not None and slow._session is None and fast.name == slow.name
        assert (fast.symmetric, fast.full_speed) == (slow.symmetric, slow.full_speed)
        np.testing.assert_allclose(fast.act_arrays(psto, proprio), slow.act_arrays(psto, proprio), atol=1e-5)
    assert make_controller("apf", "onnx").name == "apf"
    with pytest.raises(ValueError, match="runtime must be one of torch, onnx, got 'tensorrt'"):
        make_controller("psto", "tensorrt")


def test_the_shipped_onnx_sibling_is_the_export_of_the_shipped_checkpoint():
    """When the shipped checkpoint changes, re-export: python -m psto_mj.policies.learned
    psto_mj/data/psto_policy.pt psto_mj/data/psto_policy.onnx."""
    import hashlib

    import onnx

    from psto_mj.policies.onnx_graphs import onnx_info

    pt = shipped_policy_path()
    info = onnx_info(onnx.load(str(pt.with_suffix(".onnx"))))
    assert info["source_sha256"] == hashlib.sha256(pt.read_bytes()).hexdigest()


def test_a_stale_sibling_is_not_used(shipped, tmp_path):
    ckpt = tmp_path / "policy.pt"
    ckpt.write_bytes(shipped_policy_path().read_bytes())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        LearnedPolicy.untrained(5).export_onnx(ckpt.with_suffix(".onnx"))  # another actor's export
    fast = LearnedPolicy(ckpt, runtime="onnx")  # exports the checkpoint itself, in memory
    psto, proprio = _inputs(4)
    np.testing.assert_allclose(fast.act_arrays(psto, proprio), shipped.act_arrays(psto, proprio), atol=1e-5)
    with pytest.raises(ValueError, match="runtime must be one of"):
        LearnedPolicy(ckpt, runtime="tensorrt")


def test_a_policy_trained_behind_the_guard_flies_behind_it_from_pt_and_onnx(tmp_path):
    """The checkpoint's training task decides: the PPO policy shipped before 0.3.0 trained without
    the guard and asks for nothing, the shipped student and teacher trained behind it and ask for
    it; weights saved with another guard carry that one into their ``task_overrides``, through
    ``save`` and through the ONNX metadata."""
    root = Path(__file__).resolve().parents[2]
    assert LearnedPolicy(root / "checkpoints/value_noclip/model_325.pt").task_overrides == {}
    default_guard = {"guard": {"enabled": True, "margin": 0.15, "time_constant": 1.0}}
    assert make_controller("psto").task_overrides == default_guard
    policy = make_controller("teacher")
    assert policy.task_overrides == default_guard
    guard = {"enabled": True, "margin": 0.2, "time_constant": 0.8}
    policy.meta = {**policy.meta, "task": {**policy.meta["task"], "guard": guard}}
    saved = LearnedPolicy(policy.save(tmp_path / "guarded.pt"))
    assert saved.task_overrides == {"guard": guard}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        onnx = LearnedPolicy(saved.export_onnx(tmp_path / "guarded.onnx"))
    assert onnx.task_overrides == {"guard": guard}
    # The evaluation builds the controller's task with it.
    from psto_mj.evaluate import _controller_specs, build_parser

    spec = _controller_specs(build_parser(), [str(tmp_path / "guarded.pt")])[0]
    assert json.loads(spec.task_overrides)["guard"] == guard


def test_demonstrator_provenance_names_what_the_warm_start_cloned():
    from psto_mj.policies.policy_files import demonstrator_provenance

    run = {"bc_episodes": 300, "bc_controller": "pincer@p.json", "bc_dagger": 4, "init_actor": ""}
    assert demonstrator_provenance(run) == {"controller": "pincer@p.json", "dagger_rounds": 4}
    # Rounds from an init actor name it; an init actor without rounds replaced the warm start.
    rounds = {**run, "bc_dagger": 2, "init_actor": "a.pt"}
    expected = {"controller": "pincer@p.json", "dagger_rounds": 2, "init_actor": "a.pt"}
    assert demonstrator_provenance(rounds) == expected
    assert demonstrator_provenance({**run, "bc_dagger": 0, "init_actor": "a.pt"}) is None
    assert demonstrator_provenance({**run, "bc_episodes": 0}) is None
    assert demonstrator_provenance({**run, "algorithm": "distillation"}) is None  # no warm start runs
    assert demonstrator_provenance(None) is None


def test_a_students_slim_file_and_onnx_keep_its_heuristic_demonstrator(tmp_path):
    """The pincer's DAgger clone (committed): two rounds from the first four's actor, the pincer's
    parameters committed beside it; the slim file and the ONNX export keep all of it."""
    root = Path(__file__).resolve().parents[2]
    student = LearnedPolicy(root / "checkpoints/student_circ_r2/model_1.pt")
    demo = {
        "controller": "pincer@checkpoints/student_circ/pincer.json",
        "dagger_rounds": 2,
        "init_actor": "runs/student_circ/model_1.pt",
    }
    assert student.meta["demonstrator"] == demo and "teacher" not in student.meta
    slim = LearnedPolicy(student.save(tmp_path / "slim.pt"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        onnx = LearnedPolicy(slim.export_onnx(tmp_path / "slim.onnx"))
    assert slim.meta["demonstrator"] == onnx.meta["demonstrator"] == demo
    pincer = make_controller(demo["controller"].replace("checkpoints/", f"{root}/checkpoints/"))
    assert pincer.params.circulation == 2.0
