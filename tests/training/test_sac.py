"""SAC on rsl-rl: the final observations it bootstraps from, the actor held while the critics
warm up, checkpoints that resume and load as policies, and the configurations it refuses."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from psto_mj.policies.learned import LearnedPolicy, PolicyLoadError, save_checkpoint
from psto_mj.tasks.kernels import GLOBAL_STATE_DIM, GLOBAL_STATE_SLICES
from psto_mj.training.algorithms import PursuitSAC
from psto_mj.training.checkpoints import load_checkpoint, resume_config
from psto_mj.training.config import make_config
from psto_mj.training.curriculum import Curriculum, Stage
from psto_mj.training.runner import TrainingRun
from psto_mj.training.vecenv import PursuitVecEnv
from psto_mj.training.warm_start import ROWS_FILE

TIME = GLOBAL_STATE_SLICES["scalars"].start + 2
"""global_state's column of the episode's elapsed fraction (step / episode_steps)."""
OWN = GLOBAL_STATE_SLICES["own"]
TINY = {
    "num_envs": 12,
    "workers": 0,
    "steps_per_env": 8,
    "save_interval": 2,
    "bc_episodes": 2,
    "bc_epochs": 1,
    "sac_warmup": 100,  # more than one iteration's 96 transitions: updates start in the second
    "sac_batch": 32,
    "sac_updates": 2,
    "task": {"perception": False, "episode_steps": 40},
    "bc_task": {"perception": False, "episode_steps": 40},
    "bc_controller": "pincer",
}


def test_final_obs_holds_what_finished_worlds_ended_on():
    """At the time limit every world restarts; ``final_obs`` shows each row's last step (time 1.0,
    one hover step from the step before) where ``obs`` shows the new episode (time 0)."""
    stages = (Stage(2, (0.0, 0.0), (0, 0), 0.3),)  # a hovering team never captures in 5 steps
    env = PursuitVecEnv(6, Curriculum(stages), {"perception": False}, num_workers=0, max_episode_steps=5)
    try:
        before = env.get_observations()
        for step in range(1, 6):
            obs, _, dones, extras = env.step(torch.zeros(6, 2))
            if step < 5:
                assert "final_obs" not in extras and not dones.any()
                before = obs
        assert dones.all()
        final = extras["final_obs"]
        np.testing.assert_allclose(final["critic"][:, TIME].numpy(), 1.0)
        np.testing.assert_allclose(obs["critic"][:, TIME].numpy(), 0.0)
        moved = (final["critic"][:, OWN][:, :2] - before["critic"][:, OWN][:, :2]).norm(dim=1)
        jumped = (obs["critic"][:, OWN][:, :2] - before["critic"][:, OWN][:, :2]).norm(dim=1)
        assert moved.max() < 0.02 < jumped.min()  # arena radii: a hover step against a new start
        assert set(final.keys()) == set(obs.keys())
    finally:
        env.close()


def _weights(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_sac_holds_the_cloned_actor_while_its_critics_warm_up_then_trains_both():
    """A warm-started SAC run acts with its clone from the first step; with ``critic_warmup=3``
    the first updates (iterations 2 and 3) move the critics and the temperature, not the actor;
    the fourth moves the actor too."""
    cfg = make_config("teacher_sac", critic_warmup=3, sac_actor_learning_rate=1e-4, sac_alpha=0.02, **TINY)
    run = TrainingRun(cfg, None, quiet=True)
    try:
        alg = run.runner.alg
        assert isinstance(alg, PursuitSAC)
        assert alg.log_alpha.exp().item() == pytest.approx(0.02)
        assert [g["lr"] for g in alg.critic_optimizer.param_groups] == [cfg.learning_rate]
        actor0, critics0, alpha0 = _weights(alg.actor), _weights(alg.critics), alg.log_alpha.item()
        run.learn(1)  # collecting the first sac_warmup transitions: no update yet
        assert _same(actor0, _weights(alg.actor)) and _same(critics0, _weights(alg.critics))
        run.learn(2)
        actor3, critics3 = _weights(alg.actor), _weights(alg.critics)
        assert _same(actor0, actor3)
        assert not _same(critics0, critics3) and alg.log_alpha.item() != alpha0
        run.learn(1)
        assert not _same(actor3, _weights(alg.actor))
        assert [g["lr"] for g in alg.actor_optimizer.param_groups] == [1e-4]  # restored after the hold
    finally:
        run.close()


def test_a_sac_run_resumes_and_its_checkpoints_fly_as_policies(tmp_path):
    """The warm start fits the squashed Gaussian's mean to the demonstrations; 3 iterations, then
    a resumed run to 5: each iteration appears once in progress.csv, the resumed critics, targets
    and temperature are the saved ones, and the checkpoint flies as a policy whose ONNX export
    acts as torch does."""
    out = tmp_path / "sac"
    out.mkdir()
    cfg = make_config("teacher_sac", iterations=3, bc_keep_rows=True, **{**TINY, "bc_epochs": 4})
    run = TrainingRun(cfg, out, quiet=True)
    try:
        rows = np.load(out / ROWS_FILE)
        obs = TensorDict({"critic": torch.from_numpy(rows["critic"])}, batch_size=[len(rows["critic"])])
        with pytest.warns(UserWarning, match="untrained actor"):
            untrained = LearnedPolicy.untrained(seed=0, actor_cfg=cfg.actor).actor

        def error(actor: torch.nn.Module) -> float:
            with torch.no_grad():
                return float((actor(obs) - torch.from_numpy(rows["action"])).pow(2).mean())

        assert error(run.runner.alg.actor) < 0.5 * error(untrained)
        run.learn(3)
        saved = run.checkpoint()
    finally:
        run.close()
    data, _ = load_checkpoint(out)
    assert data["iteration"] == 3 and data["train_config"]["algorithm"] == "sac"
    resumed = TrainingRun(resume_config(data, iterations=5), out, resume=data, quiet=True)
    try:
        alg = resumed.runner.alg
        for key, model in (
            ("critic_state_dict", alg.critics),
            ("target_critic_state_dict", alg.target_critics),
        ):
            assert all(torch.equal(v, model.state_dict()[k]) for k, v in saved[key].items())
        assert resumed.runner.alg.log_alpha.item() == pytest.approx(saved["log_alpha"].item())
        resumed.learn(2)
    finally:
        resumed.close()
    with open(out / "progress.csv") as f:
        assert [int(r["iteration"]) for r in csv.DictReader(f)] == [0, 1, 2, 3, 4]
    policy = LearnedPolicy(out / "latest.pt")
    assert policy.kind == "teacher"
    state = np.random.default_rng(0).normal(size=(4, GLOBAL_STATE_DIM)).astype(np.float32)
    torch_actions = policy.act_state(state)
    onnx = LearnedPolicy(policy.export_onnx(tmp_path / "sac.onnx"), runtime="onnx")
    np.testing.assert_allclose(onnx.act_state(state), torch_actions, atol=1e-5)
    assert np.abs(torch_actions).max() <= data["max_speed"] + 1e-6


def test_sac_configurations_and_checkpoints_that_cannot_work_are_refused(tmp_path):
    with pytest.raises(ValueError, match="actor must be an actor with head 'gaussian' for SAC"):
        make_config("teacher_sac", actor={"kind": "teacher"})
    with pytest.raises(ValueError, match="unknown actor head 'normal'"):
        make_config("teacher", actor={"kind": "teacher", "head": "normal"})
    with pytest.raises(ValueError, match="sac_warmup must be at most sac_buffer"):
        make_config("teacher_sac", sac_warmup=200, sac_buffer=100)
    with pytest.raises(ValueError, match="sac_batch"):
        make_config("teacher_sac", sac_batch=0)
    with pytest.raises(ValueError, match=r"sac_alpha must be a number in \(0, 10\], got 0"):
        make_config("teacher_sac", sac_alpha=0)
    with pytest.raises(ValueError, match="sac_actor_learning_rate"):
        make_config("teacher_sac", sac_actor_learning_rate=-1e-4)
    # A SAC checkpoint without its critics cannot resume; nor can one resume as PPO.
    cfg = make_config("teacher_sac", iterations=1, **{**TINY, "bc_episodes": 0})
    run = TrainingRun(cfg, None, quiet=True)
    try:
        payload = run.checkpoint()
    finally:
        run.close()
    save_checkpoint(tmp_path / "whole.pt", payload)
    data, _ = load_checkpoint(tmp_path / "whole.pt")
    with pytest.raises(PolicyLoadError, match="trained with sac, not ppo"):
        resume_config(data, algorithm="ppo", actor=dataclasses.asdict(cfg)["actor"])
    del payload["critic_state_dict"]
    save_checkpoint(tmp_path / "partial.pt", payload)
    with pytest.raises(
        PolicyLoadError, match="not a psto_mj sac training checkpoint: it lacks critic_state_dict"
    ):
        load_checkpoint(tmp_path / "partial.pt")
