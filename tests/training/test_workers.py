"""Simulation workers on both backends: a Ray run repeats the local one, and a worker that
dies mid-training is replaced with new worlds while the run goes on, with a warning.

One run per backend serves every test (worker processes take seconds to start)."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from psto_mj.training.config import config_from_checkpoint, make_config
from psto_mj.training.runner import TrainingRun

# The Ray tests share one xdist worker (scripts/test.sh: --dist loadgroup), so that each module
# starts its Ray instance once.
pytestmark = pytest.mark.xdist_group("ray")

TIMING = {"wall_time", "collect_s", "learn_s", "samples_per_s"}
"""progress.csv's columns that are clock readings (everything else must repeat)."""


def _kill(pid: int) -> None:
    """SIGKILL ``pid`` and wait until it is gone (or a zombie its parent has yet to reap)."""
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                return
        except OSError:
            return
        time.sleep(0.01)


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "progress.csv") as f:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def runs(ray_instance, tmp_path_factory) -> Iterator[dict[str, tuple[TrainingRun, Path]]]:
    """The smoke preset (LiDAR on, no warm start) for 2 iterations on 2 workers, same seed, on
    each backend; left open for the tests to go on with."""
    out: dict[str, tuple[TrainingRun, Path]] = {}
    try:
        for name in ("local", "ray"):
            cfg = make_config("smoke", workers=2, backend=name, iterations=4, steps_per_env=16, bc_episodes=0)
            path = tmp_path_factory.mktemp(name)
            out[name] = (run := TrainingRun(cfg, path, quiet=True), path)
            run.learn(2)
        yield out
    finally:
        for run, _ in out.values():
            run.close()


def test_a_ray_run_repeats_the_local_run(runs):
    """Same seed, same worker count: the same rollouts and updates on either backend."""
    (local, local_out), (ray, ray_out) = runs["local"], runs["ray"]
    assert len(_rows(local_out)) == 2 and _rows(ray_out) == _rows(local_out)
    assert float(_rows(local_out)[1]["value_loss"]) > 0.0
    for key, value in local.runner.alg.actor.state_dict().items():
        assert torch.equal(ray.runner.alg.actor.state_dict()[key], value), key
    for key, value in local.runner.alg.critic.state_dict().items():
        assert torch.equal(ray.runner.alg.critic.state_dict()[key], value), key


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_a_dead_worker_is_restarted_with_new_worlds_and_the_run_goes_on(runs, backend):
    run, out = runs[backend]
    env = run.env
    pids = env.worker_pids()
    assert len(set(pids)) == 2 and os.getpid() not in pids
    # Mid-training: between two steps of a rollout (this step's actions are the actor's).
    _kill(pids[0])
    actions = torch.zeros(env.num_envs, 2)
    before = env.episode_length_buf.clone()
    with pytest.warns(RuntimeWarning, match="simulation worker 0 died .*restarted it"):
        obs, rew, dones, extras = env.step(actions)
    # Worker 0's worlds (rows 0-5: 3 worlds of 2) start new episodes, their rows ending as
    # time-outs without reward; worker 1's go on.
    assert dones[:6].all() and extras["time_outs"][:6].all() and not rew[:6].any()
    assert env.episode_length_buf[:6].eq(0).all() and extras["log"]["Workers/restarts"].item() == 1
    assert torch.isfinite(obs["critic"]).all() and torch.isfinite(obs["psto"]).all()
    assert env.worker_pids()[1] == pids[1] and env.worker_pids()[0] not in pids
    going_on = ~dones[6:].bool()
    assert torch.equal(env.episode_length_buf[6:][going_on], before[6:][going_on] + 1)

    # And in the middle of learning: a worker killed after an iteration; the next one runs.
    killed: list[int] = []

    def kill_once(*_: object) -> None:
        if not killed:
            killed.append(env.worker_pids()[1])
            _kill(killed[0])

    run.runner.iteration_callbacks.append(kill_once)
    with pytest.warns(RuntimeWarning, match="simulation worker 1 died"):
        run.learn(2)
    assert run.iteration == 4 and env.restarts == 2 and killed[0] not in env.worker_pids()
    rows = _rows(out)
    assert [r["iteration"] for r in rows] == ["0", "1", "2", "3"]
    assert all(float(r["value_loss"]) > 0 for r in rows)


def test_backend_settings_are_validated_and_old_checkpoints_run_locally():
    with pytest.raises(ValueError, match="TrainConfig.backend must be 'local' or 'ray', got 'dask'"):
        make_config("smoke", backend="dask")
    with pytest.raises(ValueError, match="TrainConfig.workers must be an integer >= 1 with backend 'ray'"):
        make_config("smoke", backend="ray", workers=0)
    saved = json.loads(json.dumps(dataclasses.asdict(make_config("smoke"))))
    del saved["backend"], saved["ray_address"]  # as written before these options existed
    old = config_from_checkpoint(saved)
    assert old.backend == "local" and old.worker_backend().is_ray is False
    assert config_from_checkpoint(saved, backend="ray").worker_backend().address is None
