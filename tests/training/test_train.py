"""Training: the VecEnv, the actor's action range, ONNX export, checkpoints, resume, bad input."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

from psto_mj.policies.learned import LearnedPolicy, PolicyLoadError
from psto_mj.policies.policy_files import read_checkpoint
from psto_mj.tasks.pursuit import GLOBAL_STATE_DIM
from psto_mj.training.checkpoints import load_checkpoint
from psto_mj.training.config import config_from_checkpoint, make_config, parse_settings
from psto_mj.training.curriculum import Curriculum, Stage
from psto_mj.training.vecenv import PursuitVecEnv
from psto_mj.validation import ConfigError

FAST = {"perception": True, "episode_steps": 40}


@pytest.fixture(scope="module")
def vecenv():
    env = PursuitVecEnv(12, Curriculum(), FAST, num_workers=0, seed=3, max_episode_steps=40)
    yield env
    env.close()


def test_vecenv_shapes_dtypes_and_auto_reset(vecenv):
    obs = vecenv.get_observations()
    assert obs["psto"].shape == (12, 2, 6, 120) and obs["psto"].dtype == torch.float32
    assert obs["proprio"].shape == (12, 12) and obs["proprio"].dtype == torch.float32
    assert obs["critic"].shape == (12, GLOBAL_STATE_DIM) and obs["critic"].dtype == torch.float32
    assert obs["intent"].shape == (12, 92) and obs["intent"].dtype == torch.float32
    finished = 0
    for _ in range(45):  # past the 40-step limit: every world ends and restarts once
        obs, rew, dones, extras = vecenv.step(torch.zeros(12, 2))
        assert rew.shape == (12,) and rew.dtype == torch.float32
        assert dones.shape == (12,) and extras["time_outs"].shape == (12,)
        # Pursuers of one world share the reward and end together.
        assert torch.equal(rew.view(6, 2)[:, 0], rew.view(6, 2)[:, 1])
        assert torch.equal(dones.view(6, 2)[:, 0], dones.view(6, 2)[:, 1])
        finished += int(dones.sum()) // 2
        if "Outcome/timeout" in extras["log"]:  # the time limit is terminal, not an rsl-rl time-out
            assert not extras["time_outs"].any()
    assert finished >= 6
    assert vecenv.episode_length_buf.max() < 40


def test_critic_rows_differ_between_agents_of_one_world(vecenv):
    critic = vecenv.get_observations()["critic"].view(6, 2, -1)
    assert not torch.allclose(critic[:, 0], critic[:, 1])
    np.testing.assert_array_equal(critic[:, 0, :4].numpy(), np.tile([1, 0, 0, 0], (6, 1)))  # agent index
    np.testing.assert_array_equal(critic[:, 1, :4].numpy(), np.tile([0, 1, 0, 0], (6, 1)))


def test_beta_samples_map_to_the_speed_limit_range(vecenv):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(1)
    obs = vecenv.get_observations()
    samples = torch.cat([policy.actor(obs, stochastic_output=True) for _ in range(200)])
    assert samples.min() >= -0.8 and samples.max() <= 0.8
    assert samples.min() < -0.7 and samples.max() > 0.7  # the whole range is reachable
    mean = policy.actor(obs)
    assert mean.abs().max() < 0.1  # untrained Beta head starts near uniform: mean ~ 0 m/s


def test_onnx_export_matches_torch(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(2)
        # Give the head non-trivial weights so the comparison means something.
        torch.manual_seed(0)
        for p in policy.actor.parameters():
            p.data.normal_(0, 0.3)
        path = policy.export_onnx(tmp_path / "p.onnx")
    onnx_policy = LearnedPolicy(path)
    rng = np.random.default_rng(0)
    psto = rng.uniform(0, 10, (5, 2, 6, 120)).astype(np.float32)
    psto[:, 1] = rng.normal(0, 1, (5, 6, 120))
    proprio = rng.normal(0, 1, (5, 12)).astype(np.float32)
    a, b = policy.act_arrays(psto, proprio), onnx_policy.act_arrays(psto, proprio)
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert np.abs(a).max() > 0.05
    assert onnx_policy.psto == policy.psto and onnx_policy.max_speed == 0.8


def tiny_teacher() -> dict:
    """Settings of a teacher run small enough for a unit test: 12 worlds without perception,
    8 steps an iteration, no warm start, a checkpoint every iteration."""
    return {
        "num_envs": 12,
        "workers": 0,
        "steps_per_env": 8,
        "bc_episodes": 0,
        "save_interval": 1,
        "task": {"perception": False, "episode_steps": 40},
    }


def run_cli(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "psto_mj.train", *args], capture_output=True, text=True, timeout=timeout
    )


def test_smoke_run_writes_everything_and_resumes(tmp_path):
    out = tmp_path / "run"
    r = run_cli("--preset", "smoke", "--out", str(out), "--iterations", "2", "--workers", "0", "--quiet")
    assert r.returncode == 0, r.stderr[-2000:]
    for name in (
        "latest.pt",
        "model_2.pt",
        "config.json",
        "policy.onnx",
        "progress.csv",
        "learning_curve.png",
    ):
        assert (out / name).is_file(), name
    assert json.loads((out / "config.json").read_text())["train"]["preset"] == "smoke"
    ckpt, _ = load_checkpoint(out)
    assert ckpt["iteration"] == 2 and ckpt["samples"] == 2 * 12 * 32
    # Pretend the curriculum had advanced, then resume: stage, iteration and optimiser carry on.
    ckpt["curriculum"]["stage"] = 1
    torch.save(ckpt, out / "latest.pt")
    # A run killed after writing iteration 2's row but before its checkpoint: the row is dropped
    # on resume, so every iteration appears once.
    with open(out / "progress.csv", "a") as f:
        f.write("2" + ",0" * 14 + "\n")
    r = run_cli(
        *("--resume", str(out), "--iterations", "3", "--workers", "0", "--quiet"),
        *("--set", "schedule=fixed", "--set", "learning_rate=5e-5"),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    resumed, _ = load_checkpoint(out)
    assert resumed["iteration"] == 3 and resumed["stage"] == 1
    assert resumed["train_config"]["schedule"] == "fixed"
    assert [g["lr"] for g in resumed["optimizer_state_dict"]["param_groups"]] == [5e-5]
    rows = (out / "progress.csv").read_text().strip().splitlines()
    assert [int(line.split(",")[0]) for line in rows[1:]] == [0, 1, 2]
    assert rows[-1].split(",")[3] == "1"  # the resumed iteration ran in stage 1
    policy = LearnedPolicy(out / "policy.onnx")
    assert policy.meta["iteration"] == 3


def test_bad_inputs_get_clear_errors(tmp_path):
    r = run_cli("--preset", "huge")
    assert r.returncode == 2 and "unknown preset 'huge'" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    r = run_cli("--resume", str(bad))
    assert r.returncode == 2 and "not a readable checkpoint" in r.stderr
    with pytest.raises(PolicyLoadError, match="not a readable checkpoint"):
        LearnedPolicy(bad)
    r = run_cli("--resume", str(tmp_path / "gone.pt"))
    assert r.returncode == 2 and "gone.pt does not exist" in r.stderr
    with pytest.raises(PolicyLoadError, match="gone.pt does not exist: give the path of a checkpoint"):
        read_checkpoint(tmp_path / "gone.pt")
    with pytest.raises(PolicyLoadError, match="is a directory, not a file"):
        read_checkpoint(tmp_path)
    # A checkpoint whose actor has other layer sizes: the architecture check names it.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        actor = LearnedPolicy.untrained(0).actor
    state = actor.state_dict()
    state["mlp.0.weight"] = torch.zeros(64, state["mlp.0.weight"].shape[1])
    fake = {"format": "psto_mj.checkpoint", "actor_cfg": {"hidden_dims": [256, 128]}, "psto": {}}
    fake.update(actor_state_dict=state, max_speed=0.8)
    torch.save(fake, tmp_path / "other.pt")
    with pytest.raises(PolicyLoadError, match="another architecture"):
        LearnedPolicy(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="multiple of 12"):
        PursuitVecEnv(10, Curriculum(), FAST, num_workers=0)
    with pytest.raises(ValueError, match="unknown preset"):
        make_config("nope")
    with pytest.raises(ValueError, match="schedule must be 'adaptive' or 'fixed', got 'cosine'"):
        make_config("smoke", schedule="cosine")
    r = run_cli("--preset", "smoke", "--stage", "99")
    assert r.returncode == 2 and "--stage must be in [0, 8]" in r.stderr
    # A slim policy file is a checkpoint, but not one training can resume from.
    from psto_mj.policies.learned import shipped_policy_path

    with pytest.raises(
        PolicyLoadError, match="not a psto_mj training checkpoint: it lacks curriculum, train_config"
    ):
        load_checkpoint(shipped_policy_path())


def test_importing_the_command_line_leaves_the_environment_and_torch_alone():
    code = (
        "import os, sys, psto_mj; before = dict(os.environ); import psto_mj.train as t; "
        "assert dict(os.environ) == before and 'torch' not in sys.modules; "
        "assert t.make_config('smoke').rsl_rl_cfg(0.8)['algorithm']['class_name'] == "
        "'psto_mj.training.algorithms:PursuitPPO'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


def test_an_incompatible_rsl_rl_is_named_not_blamed_on_the_weights(monkeypatch):
    """rsl-rl 5 -> 6 changed a signature under the actor; the error names versions and the fix."""
    import importlib.metadata

    from rsl_rl.modules import distribution

    from psto_mj.policies.learned import LibraryMismatchError, shipped_policy_path

    def old_signature(self, output_dim):  # a BetaDistribution without action_range
        raise AssertionError("not reached")

    monkeypatch.setattr(distribution.BetaDistribution, "__init__", old_signature)
    with pytest.raises(LibraryMismatchError) as info:
        LearnedPolicy(shipped_policy_path())
    message = str(info.value)
    assert f"rsl-rl-lib {importlib.metadata.version('rsl-rl-lib')}" in message
    assert "tested with rsl-rl-lib 6." in message and "bash scripts/setup.sh" in message
    assert "do not fit the actor architecture" not in message


def test_learning_rate_schedule_reaches_rsl_rl():
    assert make_config("smoke").rsl_rl_cfg(0.8)["algorithm"]["schedule"] == "adaptive"
    fixed = make_config("smoke", schedule="fixed", learning_rate=1e-4).rsl_rl_cfg(0.8)["algorithm"]
    assert fixed["schedule"] == "fixed" and fixed["learning_rate"] == 1e-4


def test_set_overrides_parse_json_and_fail_on_unknown_fields():
    got = parse_settings(["schedule=fixed", "learning_rate=1e-4", "clipped_value_loss=true"])
    assert got == {"schedule": "fixed", "learning_rate": 1e-4, "clipped_value_loss": True}
    assert parse_settings(["critic_hidden=[64, 64]"]) == {"critic_hidden": (64, 64)}
    assert make_config("smoke", **parse_settings(["epochs=3"])).epochs == 3
    with pytest.raises(ValueError, match="KEY one of .*clipped_value_loss"):
        parse_settings(["lr=1e-4"])
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        parse_settings(["schedule"])
    with pytest.raises(ValueError, match="clipped_value_loss must be true or false, got 'maybe'"):
        make_config("smoke", **parse_settings(["clipped_value_loss=maybe"]))


def test_value_clipping_is_off_by_default_and_old_checkpoints_keep_theirs():
    cfg = make_config("smoke")
    assert cfg.rsl_rl_cfg(0.8)["algorithm"]["use_clipped_value_loss"] is False
    saved = json.loads(json.dumps(dataclasses.asdict(cfg)))
    del saved["clipped_value_loss"], saved["schedule"]  # as written before these options existed
    old = config_from_checkpoint(saved)
    assert old.clipped_value_loss is True and old.schedule == "adaptive"
    assert config_from_checkpoint(saved, clipped_value_loss=False).clipped_value_loss is False


def test_stage_demonstrators_fill_in_bc_controller_and_are_checked():
    stages = [
        dataclasses.asdict(s) for s in (Stage(2, (1.0, 1.0), (0, 3), 1.4), Stage(3, (2.0, 2.0), (6, 6), 1.4))
    ]
    cfg = make_config(
        "smoke",
        bc_controller="pincer",
        bc_stages=2,
        stages=tuple(stages),
        **parse_settings(['bc_stage_controllers=["", "lookahead"]']),
    )
    assert cfg.bc_stage_controllers == ("", "lookahead")
    assert cfg.stage_controllers() == ["pincer", "lookahead"]
    assert make_config("smoke", bc_controller="pincer", bc_stages=2).stage_controllers() == ["pincer"] * 2
    # Only as many stages as the curriculum has take part in the warm start.
    assert make_config("smoke", bc_controller="pincer", bc_stages=9).stage_controllers() == ["pincer"] * len(
        make_config("smoke").stages
    )
    for bad in (("lookahead",), ("", "", "apf"), ("", 3)):
        with pytest.raises(ConfigError, match="bc_stage_controllers must be empty or 2 demonstrator specs"):
            make_config(
                "smoke", bc_controller="pincer", bc_stages=2, stages=tuple(stages), bc_stage_controllers=bad
            )
    saved = json.loads(json.dumps(dataclasses.asdict(cfg)))
    # JSON's list comes back as a tuple
    assert config_from_checkpoint(saved).bc_stage_controllers == ("", "lookahead")
    del saved["bc_stage_controllers"]  # a checkpoint from before the option
    assert config_from_checkpoint(saved).stage_controllers() == ["pincer", "pincer"]


def test_curriculum_advances_on_success_rate_and_keeps_its_state():
    c = Curriculum((Stage(2, (0.5, 0.5), (0, 0), 2.0), Stage(3, (1.0, 1.0), (0, 3), 1.4)), 0.75, 8, 10)
    assert not c.record([True] * 9)  # fewer than min_episodes in the stage
    assert c.record([True])  # 10 episodes, success 1.0 over the last 8
    assert c.stage == 1 and c.current.team_size == 3 and c.success_rate == 0.0
    assert not c.record([True] * 50)  # the last stage stays
    clone = Curriculum(c.stages, 0.75, 8, 10)
    clone.load_state_dict(c.state_dict())
    assert clone.stage == 1 and clone.success_rate == 1.0
    sample = c.current.sample(np.random.default_rng(0))
    assert sample["evader_speed"] == 1.0 and 0 <= sample["num_obstacles"] <= 3


def test_team_size_change_rebuilds_worlds_with_the_same_rows():
    stages = (Stage(2, (0.0, 0.0), (0, 0), 5.0), Stage(3, (0.0, 0.0), (0, 0), 5.0))
    env = PursuitVecEnv(6, Curriculum(stages, 0.5, 2, 2), {"perception": False}, num_workers=0)
    try:
        assert env.team == 2 and env.num_worlds == 3
        for _ in range(60):  # a 5 m capture radius: the team captures quickly, the stage advances
            obs, rew, dones, extras = env.step(torch.full((6, 2), 0.8) * torch.tensor([1.0, 0.0]))
            if env.team == 3:
                break
        assert env.team == 3 and env.num_worlds == 2
        assert dones.all() and extras["time_outs"].all()
        assert obs["psto"].shape[0] == 6 and obs["critic"][:, :4].sum(0).tolist() == [2, 2, 2, 0]
    finally:
        env.close()


def test_slim_policy_file_round_trips(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(4)
    path = policy.save(tmp_path / "slim.pt")
    again = LearnedPolicy(path)
    rng = np.random.default_rng(1)
    psto = rng.uniform(0, 5, (3, 2, 6, 120)).astype(np.float32)
    proprio = rng.normal(size=(3, 12)).astype(np.float32)
    np.testing.assert_array_equal(policy.act_arrays(psto, proprio), again.act_arrays(psto, proprio))
    assert path.stat().st_size < 2e6


def test_teacher_preset_trains_the_entity_set_actor_on_global_state_without_perception():
    cfg = make_config("teacher")
    rsl = cfg.rsl_rl_cfg(0.8)
    assert rsl["obs_groups"]["actor"] == ["critic"]
    assert rsl["actor"]["class_name"] == "MLPModel"
    assert rsl["actor"]["network_cfg"]["class_name"] == "psto_mj.policies.teacher:EntitySetNetwork"
    assert cfg.task["perception"] is False and cfg.bc_task["perception"] is True
    # No crash may pay: a collision costs more than a whole episode of time penalty plus the timeout.
    from psto_mj.tasks.config import TaskConfig, apply_overrides

    task = apply_overrides(TaskConfig(), cfg.task)
    assert task.reward.collision < -(task.reward.w_time * task.episode_steps - task.reward.timeout)
    with pytest.raises(ValueError, match="unknown actor kind 'mlp'"):
        make_config("teacher", actor={"kind": "mlp"})
    with pytest.raises(ValueError, match="unknown TaskConfig option 'lidarr'"):
        make_config("teacher", bc_task={"lidarr": {}})


def test_replay_draws_earlier_stages_of_the_team_and_leaves_runs_without_it_unchanged():
    stages = (
        Stage(2, (0.5, 0.5), (0, 0), 2.0),
        Stage(3, (0.7, 0.7), (1, 1), 2.0),
        Stage(2, (0.9, 0.9), (2, 2), 1.8),
        Stage(2, (1.2, 1.2), (3, 3), 1.4),
    )
    c = Curriculum(stages, 0.75, 8, 10, replay=0.4, stage=3)
    mix = c.mix()
    assert mix.current == stages[3] and mix.earlier == (stages[0], stages[2])  # not the team of 3
    rng = np.random.default_rng(5)
    draws = [mix.sample(rng) for _ in range(2000)]
    replayed = [d for d, r in draws if r]
    assert 0.37 < len(replayed) / len(draws) < 0.43
    assert {d["evader_speed"] for d in replayed} == {0.5, 0.9}
    assert {d["evader_speed"] for d, r in draws if not r} == {1.2}
    # Without replay a mix draws exactly what the bare stage draws (old runs stay bit for bit).
    plain = Curriculum(stages, replay=0.0, stage=3).mix()
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    assert [plain.sample(a)[0] for _ in range(50)] == [stages[3].sample(b) for _ in range(50)]
    with pytest.raises(ValueError, match="replay"):
        Curriculum(stages, replay=1.0)


def test_replayed_episodes_do_not_count_towards_advancing():
    stages = (Stage(2, (0.0, 0.0), (0, 0), 5.0), Stage(2, (0.0, 0.0), (0, 0), 0.3))
    curriculum = Curriculum(stages, 0.99, 1000, 1000, replay=0.5, stage=1)
    env = PursuitVecEnv(8, curriculum, {"perception": False}, num_workers=0, max_episode_steps=40)
    try:
        finished = []
        for _ in range(120):  # stage 0's 5 m radius captures at once; stage 1's 0.3 m hardly
            env.step(torch.full((8, 2), 0.8) * torch.tensor([1.0, 0.0]))
            finished += env.pop_finished()
    finally:
        env.close()
    replayed = [ep for ep in finished if ep["replayed"]]
    own = [ep for ep in finished if not ep["replayed"]]
    assert replayed and own
    assert curriculum.episodes_in_stage == len(own) and curriculum.stage == 1
    assert len(curriculum.recent) == len(own)


@pytest.mark.parametrize("bootstrap", [False, True])
def test_the_time_limit_is_terminal_unless_asked_to_bootstrap(bootstrap):
    """The task's time limit ends episodes as terminal states (no rsl-rl time-out) by default;
    ``bootstrap_time_limit`` reports them as time-outs, as runs before the option did."""
    stages = (Stage(2, (0.0, 0.0), (0, 0), 0.3),)  # a hovering team never captures in 5 steps
    env = PursuitVecEnv(
        4,
        Curriculum(stages),
        {"perception": False},
        num_workers=0,
        max_episode_steps=5,
        bootstrap_time_limit=bootstrap,
    )
    try:
        for _ in range(5):
            _, _, dones, extras = env.step(torch.zeros(4, 2))
        assert [ep["outcome"] for ep in env.pop_finished()] == ["timeout", "timeout"]
        assert dones.all() and extras["time_outs"].tolist() == [bootstrap] * 4
    finally:
        env.close()
    saved = json.loads(json.dumps(dataclasses.asdict(make_config("smoke"))))
    del saved["bootstrap_time_limit"]  # a checkpoint from before the option
    assert config_from_checkpoint(saved).bootstrap_time_limit is True
    assert make_config("smoke").bootstrap_time_limit is False


def test_a_teacher_with_contact_features_starts_as_the_narrower_teacher_and_its_critic(tmp_path):
    from psto_mj.policies.learned import DEFAULT_TEACHER_CFG
    from psto_mj.training.runner import TrainingRun, train

    tiny = tiny_teacher()
    train(make_config("teacher", iterations=1, **tiny), tmp_path / "narrow", quiet=True)
    narrow = tmp_path / "narrow" / "model_1.pt"
    saved = torch.load(narrow, weights_only=False)
    wide_cfg = {**DEFAULT_TEACHER_CFG, "proximity": 0.06}
    run = TrainingRun(
        make_config("teacher", actor=wide_cfg, init_actor=str(narrow), **tiny), None, quiet=True
    )
    try:
        alg = run.runner.alg
        for key, value in alg.critic.state_dict().items():
            torch.testing.assert_close(value, saved["critic_state_dict"][key])
        obs = run.env.get_observations()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            before = LearnedPolicy(narrow)
        state = obs["critic"].numpy()
        wide = alg.actor(obs).detach().numpy()
        np.testing.assert_allclose(wide, before.act_state(state), atol=1e-5)  # the same function
        # The new inputs' weights start at zero, the old ones where they were.
        head = alg.actor.mlp.head[0].weight
        assert torch.all(head[:, -3:] == 0) and torch.any(head[:, :-3] != 0)
    finally:
        run.close()
    # A wider init actor does not narrow into a plainer configuration.
    with pytest.raises(PolicyLoadError, match="architecture"):
        wide_init = tmp_path / "wide.pt"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            LearnedPolicy.untrained(0, actor_cfg=wide_cfg).save(wide_init)
        TrainingRun(make_config("teacher", init_actor=str(wide_init), **tiny), None, quiet=True)


def test_critic_warmup_trains_the_critic_alone_then_both(tmp_path):
    """With ``critic_warmup=2`` the first two PPO updates leave every actor weight as it was and
    move the critic; the third moves the actor too."""
    from psto_mj.training.runner import TrainingRun

    tiny = tiny_teacher()
    run = TrainingRun(make_config("teacher", critic_warmup=2, **tiny), None, quiet=True)
    try:
        alg = run.runner.alg

        def snapshot():
            return (
                [p.detach().clone() for p in alg.actor.parameters()],
                [p.detach().clone() for p in alg.critic.parameters()],
            )

        actor0, critic0 = snapshot()
        run.learn(2)
        actor2, critic2 = snapshot()
        assert all(torch.equal(a, b) for a, b in zip(actor0, actor2, strict=True))
        assert not all(torch.equal(a, b) for a, b in zip(critic0, critic2, strict=True))
        run.learn(1)
        actor3, _ = snapshot()
        assert not all(torch.equal(a, b) for a, b in zip(actor2, actor3, strict=True))
        assert all(p.requires_grad for p in alg.actor.parameters())
    finally:
        run.close()
    with pytest.raises(ValueError, match="critic_warmup"):
        make_config("teacher", critic_warmup=-1)
    with pytest.raises(ValueError, match="bc_kappa"):
        make_config("teacher", bc_kappa=1.0)


def test_finetune_preset_needs_a_student_cycles_the_teams_and_flies_at_full_speed():
    with pytest.raises(ValueError, match=r"TrainConfig.init_actor must be the distilled student"):
        make_config("finetune")
    cfg = make_config("finetune", init_actor="student.pt")
    assert cfg.algorithm == "ppo" and cfg.critic_warmup > 0 and cfg.schedule == "fixed"
    curriculum = cfg.curriculum()
    teams = []
    for _ in range(8):  # each stage runs its 100 episodes, then the next, whatever the captures
        teams.append(curriculum.current.team_size)
        assert not curriculum.record([False] * 99)
        assert curriculum.record([True])
    assert teams == [2, 2, 3, 4, 2, 2, 3, 4]
    from psto_mj.tasks.config import TaskConfig, apply_overrides

    task = apply_overrides(TaskConfig(), cfg.task)
    assert task.full_speed and task.guard.enabled and task.evader.brake and task.randomization.enabled
    reward = task.reward
    assert (reward.w_pursuit, reward.w_coord, reward.w_form, reward.w_safety) == (0, 0, 0, 0)
    assert reward.w_time > 0 and reward.capture > 0
    r = run_cli("--preset", "finetune", "--out", "unused")
    assert r.returncode == 2 and "--init PATH" in r.stderr and "Traceback" not in r.stderr


def test_anchor_holds_the_actor_near_its_init_weights_and_resumes_with_them(tmp_path):
    """With ``anchor=0.5`` every optimiser step ends halfway back to the init actor, so no actor
    weight strays further than about one Adam step (at most ~3 learning rates) from it; without
    the anchor the same updates carry some weights several steps away. A resumed run pulls back
    to the init actor too, not to its checkpoint."""
    from psto_mj.training.runner import TrainingRun, train

    tiny = tiny_teacher()
    train(make_config("teacher", iterations=1, **tiny), tmp_path / "init", quiet=True)
    init_path = tmp_path / "init" / "model_1.pt"
    init = torch.load(init_path, weights_only=False)["actor_state_dict"]
    lr = 1e-3

    def drift(anchor: float) -> float:
        cfg = make_config(
            "teacher", init_actor=str(init_path), anchor=anchor, learning_rate=lr, schedule="fixed", **tiny
        )
        run = TrainingRun(cfg, None, quiet=True)
        try:
            run.learn(2)
            named = run.runner.alg.actor.named_parameters()
            return max((p.detach() - init[name]).abs().max().item() for name, p in named)
        finally:
            run.close()

    free, held = drift(0.0), drift(0.5)
    assert held <= 3.5 * lr < 5 * lr < free
    # Resumed: the anchor is the init actor again (its weights, not the checkpoint's).
    train(
        make_config("teacher", init_actor=str(init_path), anchor=0.5, iterations=1, **tiny),
        tmp_path / "a",
        quiet=True,
    )
    payload, _ = load_checkpoint(tmp_path / "a" / "latest.pt")
    cfg = make_config("teacher", init_actor=str(init_path), anchor=0.5, **tiny)
    run = TrainingRun(cfg, None, resume=payload, quiet=True)
    try:
        alg = run.runner.alg
        assert alg.anchor_rate == 0.5
        with torch.no_grad():
            for name, p in alg.actor.named_parameters():
                p.copy_(init[name] + 1.0)  # far from the init actor and from the checkpoint
        alg.optimizer.step()  # no gradients: only the pull moves the weights
        for name, p in alg.actor.named_parameters():
            torch.testing.assert_close(p.detach(), init[name] + 0.5)
    finally:
        run.close()
    with pytest.raises(ValueError, match=r"TrainConfig.anchor must be a number in \[0, 1\)"):
        make_config("finetune", init_actor="student.pt", anchor=1.0)
    with pytest.raises(
        ValueError, match=r"TrainConfig.anchor must be 0 unless PPO starts from an init actor"
    ):
        make_config("teacher", anchor=0.1)
