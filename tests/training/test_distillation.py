"""DAgger distillation of a teacher into the PSTO student: the error falls, the run resumes."""

from __future__ import annotations

import csv
import warnings

import numpy as np
import torch

from psto_mj.policies.learned import DEFAULT_TEACHER_CFG, LearnedPolicy
from psto_mj.tasks import make_env
from psto_mj.training.checkpoints import load_checkpoint, resume_config
from psto_mj.training.config import make_config
from psto_mj.training.runner import train


def random_teacher(path):
    """A teacher with non-trivial random weights: a fixed mapping the student must learn."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(7, actor_cfg=DEFAULT_TEACHER_CFG)
    gen = torch.Generator().manual_seed(7)
    for p in policy.actor.parameters():
        p.data.normal_(0.0, 0.2, generator=gen)
    return policy.save(path)


def recorded_collect(monkeypatch) -> list[tuple]:
    """Record the controller and labeller of each warm-start ``collect`` call (it still collects)."""
    import psto_mj.training.warm_start as warm_start

    calls: list[tuple] = []
    collect = warm_start.collect

    def recording(controller, *args, **kwargs):
        calls.append((controller, kwargs.get("labeler", "")))
        return collect(controller, *args, **kwargs)

    monkeypatch.setattr(warm_start, "collect", recording)
    return calls


def teacher_and_init(tmp_path) -> tuple:
    """A random teacher file and an untrained PSTO actor file (its path as a string)."""
    teacher_path = random_teacher(tmp_path / "teacher.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        init = str(LearnedPolicy.untrained(3).save(tmp_path / "init.pt"))
    return teacher_path, init


def held_out_error(student: LearnedPolicy, teacher: LearnedPolicy) -> float:
    """Mean squared action difference on states of episodes the run never saw (seed 99)."""
    env = make_env(2, 3, 1.0, seed=99, episode_steps=40)
    errors = []
    ts = env.reset()
    for _ in range(30):
        obs = ts.observation
        a_teacher = teacher.act(obs)
        errors.append(((student.act(obs) - a_teacher) ** 2).mean())
        ts = env.step(a_teacher)
        if ts.last():
            ts = env.reset()
    return float(np.mean(errors))


def learns_and_names_its_teacher(cfg, out, teacher_path) -> dict:
    """Train ``cfg`` into ``out``: the actor's held-out error against the teacher falls to under
    half its starting actor's (``cfg.init_actor``, else an untrained one), and the checkpoint
    names the teacher. Returns the checkpoint."""
    teacher = LearnedPolicy(teacher_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        start = LearnedPolicy(cfg.init_actor) if cfg.init_actor else LearnedPolicy.untrained(cfg.seed)
        before = held_out_error(start, teacher)
    train(cfg, out, quiet=True)
    after = held_out_error(LearnedPolicy(out / "latest.pt"), teacher)
    assert after < 0.5 * before, (before, after)
    ckpt, _ = load_checkpoint(out)
    assert ckpt["teacher"]["path"] == str(teacher_path)
    assert ckpt["teacher"]["actor_cfg"]["kind"] == "teacher"
    return ckpt


def test_distillation_reduces_the_student_teacher_error_on_held_out_states_and_resumes(tmp_path):
    teacher_path = random_teacher(tmp_path / "teacher.pt")
    cfg = make_config(
        "student",
        teacher_checkpoint=str(teacher_path),
        num_envs=12,
        workers=0,
        iterations=6,
        steps_per_env=32,
        learning_rate=1e-3,
        task={"episode_steps": 40, "randomization": {"enabled": True}},
    )
    out = tmp_path / "student"
    ckpt = learns_and_names_its_teacher(cfg, out, teacher_path)
    assert "student_state_dict" in ckpt and ckpt["iteration"] == 6
    # Resume for two more iterations: the teacher comes back from the checkpoint itself.
    resumed_cfg = resume_config(ckpt, iterations=8)
    train(resumed_cfg, out, ckpt, quiet=True)
    again, _ = load_checkpoint(out)
    assert again["iteration"] == 8
    for key, value in ckpt["teacher_state_dict"].items():
        torch.testing.assert_close(again["teacher_state_dict"][key], value)  # frozen
    with open(out / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == list(range(8))
    losses = [float(r["behavior_loss"]) for r in rows]
    assert np.isfinite(losses).all() and losses[-1] < losses[0]
    # The student is a PSTO policy: it loads and exports like the shipped one.
    student = LearnedPolicy(out / "policy.onnx")
    assert student.kind == "psto"


def test_a_student_starts_from_its_init_actor_and_acts_on_its_mean(tmp_path):
    import pytest

    from psto_mj.policies.compat import PolicyLoadError
    from psto_mj.training.runner import TrainingRun

    teacher_path, init_path = teacher_and_init(tmp_path)
    base = {"teacher_checkpoint": str(teacher_path), "num_envs": 12, "workers": 0, "steps_per_env": 8}
    run = TrainingRun(make_config("student", init_actor=str(init_path), **base), None, quiet=True)
    try:
        init = torch.load(init_path, weights_only=False)["actor_state_dict"]
        for key, value in run.runner.alg.student.state_dict().items():
            torch.testing.assert_close(value, init[key])
        obs = run.env.get_observations()
        action = run.runner.alg.act(obs)
        torch.testing.assert_close(action, run.runner.alg.student(obs))  # the mean, not a sample
        torch.testing.assert_close(run.runner.alg.act(obs), action)
    finally:
        run.close()
    # An init actor of another architecture (here the teacher itself) is refused by name.
    with pytest.raises(PolicyLoadError, match="architecture"):
        TrainingRun(make_config("student", init_actor=str(teacher_path), **base), None, quiet=True)


def offline_dagger_config(teacher_path, **fields):
    """A tiny warm start with ``teacher_path`` as demonstrator, one DAgger round, one PPO iteration
    (``fields`` change any of it)."""
    stage = {"team_size": 2, "speed": (1.0, 1.0), "obstacles": (3, 3), "capture_radius": 1.4}
    tiny = {
        "bc_controller": str(teacher_path),
        "bc_episodes": 3,
        "bc_dagger": 1,
        "bc_epochs": 25,
        "critic_warmup": 1,
        "iterations": 1,
        "num_envs": 12,
        "workers": 0,
        "steps_per_env": 8,
        "mini_batches": 2,
        "stages": (stage,),
        "task": {"episode_steps": 40, "randomization": {"enabled": True}},
    }
    return make_config("default", **{**tiny, **fields})


def test_an_offline_dagger_clone_of_a_teacher_file_learns_it_and_records_it_as_its_teacher(tmp_path):
    """The warm start with a policy file as demonstrator (``bc_controller``) and DAgger rounds is
    a distillation too: the PSTO actor's error against that teacher falls on held-out states,
    and the checkpoint and the slim policy name the teacher they learned from."""
    teacher_path = random_teacher(tmp_path / "teacher.pt")
    cfg = offline_dagger_config(teacher_path)
    out = tmp_path / "clone"
    ckpt = learns_and_names_its_teacher(cfg, out, teacher_path)
    slim = LearnedPolicy(LearnedPolicy(out / "latest.pt").save(tmp_path / "slim.pt"))
    assert slim.meta["teacher"]["path"] == str(teacher_path)
    assert slim.meta["demonstrator"]["controller"] == str(teacher_path)
    assert slim.meta["wall_time"] == ckpt["wall_time"] > 0


def test_dagger_rounds_from_an_init_actor_learn_the_teacher_from_the_actors_own_flights(tmp_path):
    """``init_actor`` with DAgger rounds: no demonstrator episodes and no first fit; the init
    actor flies, the teacher labels, and the refit on those rows alone halves its held-out error."""
    import json

    teacher_path, init_path = teacher_and_init(tmp_path)
    out = tmp_path / "rounds"
    cfg = offline_dagger_config(teacher_path, init_actor=str(init_path))
    learns_and_names_its_teacher(cfg, out, teacher_path)
    stats = json.loads((out / "warm_start.json").read_text())
    assert "capture_rate" not in stats  # the demonstrator never flew
    assert stats["init_actor"] == str(init_path)
    (only,) = stats["dagger"]
    assert stats["samples"] == only["samples"] > 0  # every row is from the init actor's round
    assert stats["action_mse"] == only["action_mse"]


def test_a_continued_clone_refits_on_its_predecessors_rows_and_its_own(tmp_path):
    """``bc_keep_rows`` writes every row of the warm start; a run that continues the clone
    (``init_actor``) with ``bc_rows`` fits on those rows and its own round's, which the file it
    keeps then holds in that order. A run whose warm start does not run refuses both options."""
    import json

    import pytest

    from psto_mj.training.warm_start import ROWS_FILE, load_rows
    from psto_mj.validation import ConfigError

    teacher_path = random_teacher(tmp_path / "teacher.pt")
    first = tmp_path / "first"
    train(offline_dagger_config(teacher_path, bc_epochs=1, bc_keep_rows=True), first, quiet=True)
    first_stats = json.loads((first / "warm_start.json").read_text())
    widths = {"psto": (2, 6, 120), "proprio": (12,), "critic": (59,), "intent": (92,)}
    kept = load_rows(first / ROWS_FILE, widths)
    assert len(kept) == first_stats["samples"] > 0

    second = tmp_path / "second"
    cfg = offline_dagger_config(
        teacher_path,
        bc_epochs=1,
        init_actor=str(first / "latest.pt"),
        bc_rows=str(first / ROWS_FILE),
        bc_keep_rows=True,
    )
    train(cfg, second, quiet=True)
    stats = json.loads((second / "warm_start.json").read_text())
    assert stats["rows_loaded"] == len(kept) and stats["rows_from"] == str(first / ROWS_FILE)
    (only,) = stats["dagger"]
    both = load_rows(second / ROWS_FILE, widths)
    assert len(both) == stats["samples"] == only["samples"] > len(kept)
    np.testing.assert_array_equal(both.action[: len(kept)], kept.action)
    assert both.outcomes[: len(kept.outcomes)] == kept.outcomes

    with pytest.raises(ConfigError, match="bc_rows must be unset unless the warm start runs"):
        make_config("student", teacher_checkpoint=str(teacher_path), bc_rows=str(first / ROWS_FILE))
    with pytest.raises(ConfigError, match="bc_keep_rows"):
        offline_dagger_config(teacher_path, init_actor=str(first), bc_dagger=0, bc_keep_rows=True)


def test_dagger_rounds_at_full_speed_fly_the_clone_so_and_name_a_full_speed_labeller_as_teacher(
    tmp_path, monkeypatch
):
    """``bc_full_speed``: the clone flies its rounds as ``PATH+full`` (tested in
    tests/policies/test_learned.py), and a ``PATH+full`` labeller is still the run's teacher,
    recorded as flown at full speed."""
    flown = recorded_collect(monkeypatch)
    teacher_path, init = teacher_and_init(tmp_path)
    for full in (False, True):
        cfg = offline_dagger_config(f"{teacher_path}+full", init_actor=init, bc_full_speed=full, bc_epochs=2)
        train(cfg, tmp_path / f"full_{full}", quiet=True)
        ckpt, _ = load_checkpoint(tmp_path / f"full_{full}")
        assert ckpt["teacher"]["path"] == str(teacher_path) and ckpt["teacher"]["flown"] == "+full"
    (mean, mean_label), (fast, fast_label) = flown
    assert mean.endswith("actor.pt") and fast.endswith("actor.pt+full")  # the round's clone, at full speed
    assert mean_label == fast_label == [f"{teacher_path}+full"]  # one stage, its labeller


def test_dagger_rounds_label_each_stage_with_its_own_demonstrator(tmp_path, monkeypatch):
    """``bc_stage_controllers``: the rounds hand each stage's labeller to the collection, the run
    records them in ``warm_start.json`` and the policy's provenance, and the teacher file labels
    the stage left at ""."""
    import json

    calls = recorded_collect(monkeypatch)
    teacher_path, init = teacher_and_init(tmp_path)
    two = {"team_size": 2, "speed": (1.0, 1.0), "obstacles": (3, 3), "capture_radius": 1.4}
    three = {**two, "team_size": 3, "obstacles": (0, 0)}

    def run(name: str, controllers: tuple[str, str]):
        cfg = offline_dagger_config(
            teacher_path,
            init_actor=init,
            bc_epochs=2,
            bc_stages=2,
            stages=(two, three),
            bc_stage_controllers=controllers,
        )
        train(cfg, tmp_path / name, quiet=True)
        return load_checkpoint(tmp_path / name)[0]

    ckpt = run("run", ("", "pincer"))
    assert [label for _, label in calls] == [[str(teacher_path), "pincer"]]
    stats = json.loads((tmp_path / "run" / "warm_start.json").read_text())
    assert stats["stage_controllers"] == [str(teacher_path), "pincer"]
    slim = LearnedPolicy(tmp_path / "run" / "latest.pt")
    assert slim.meta["demonstrator"]["stage_controllers"] == ["", "pincer"]
    assert ckpt["teacher"]["path"] == str(teacher_path)  # it labelled the stage left at ""
    # With a demonstrator for every stage the teacher file labels nothing, and is not recorded.
    ckpt = run("own", ("pincer", "pincer"))
    assert calls[-1][1] == ["pincer", "pincer"]
    assert not ckpt.get("teacher")
