"""A training run on rsl-rl: the runner subclasses, :class:`TrainingRun` and :func:`train` (the
algorithm subclasses are :mod:`psto_mj.training.algorithms`').

The loop is rsl-rl's own ``OnPolicyRunner.learn`` (its ``OffPolicyRunner`` for SAC adds nothing
to it, so :class:`PursuitRunner` serves both). :class:`PursuitRunner` writes psto_mj
checkpoints (``latest.pt`` after every iteration, ``model_<N>.pt`` every ``save_interval``, both
atomically), :class:`~psto_mj.training.algorithms.PursuitPPO` runs the rollout on one torch
thread and the update on ``learner_threads``, and rsl-rl's per-iteration callback writes
progress.csv and the progress bar.

Across GPUs (``torchrun``), rsl-rl runs its NCCL data-parallel PPO with one learner per GPU
(``cuda:$LOCAL_RANK``); every rank simulates its own worlds with a seed offset by its rank,
and only rank 0 writes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rsl_rl.algorithms import SAC
from rsl_rl.runners import DistillationRunner, OnPolicyRunner

from psto_mj.policies.architectures import observation_example
from psto_mj.policies.compat import library_mismatch, raised_in
from psto_mj.policies.learned import LearnedPolicy
from psto_mj.policies.policy_files import demonstrator_provenance, save_checkpoint
from psto_mj.tasks.config import TaskConfig, apply_overrides, config_to_dict
from psto_mj.training.algorithms import PursuitPPO, PursuitSAC
from psto_mj.training.checkpoints import (
    load_actor_weights,
    load_into,
    make_payload,
    read_init_actor,
    read_teacher,
    teacher_provenance,
    widen_inputs,
)
from psto_mj.training.config import TrainConfig
from psto_mj.training.progress import ProgressLog, plot_learning_curve, progress_row
from psto_mj.training.threads import passive_openmp


class PursuitRunner(OnPolicyRunner):
    """rsl-rl's ``OnPolicyRunner`` whose checkpoints are psto_mj's.

    rsl-rl's loop calls :meth:`save` every ``save_interval`` iterations; the training run sets
    that to 1, and this override writes ``latest.pt`` after every iteration and ``model_<N>.pt``
    (N = iterations completed) every ``keep_every`` iterations and at the end, atomically, with
    the payload ``make_payload()`` returns. A killed run thus loses at most one iteration.
    """

    def __init__(
        self,
        env: Any,
        train_cfg: dict[str, Any],
        log_dir: str | None,
        device: str,
        make_payload: Callable[[], dict[str, Any]],
        keep_every: int,
    ) -> None:
        super().__init__(env, train_cfg, log_dir, device)
        self.make_payload, self.keep_every = make_payload, keep_every
        self.end_iteration: int | None = None
        self._saved: int | None = None

    @property
    def completed(self) -> int:
        """Iterations completed (rsl-rl counts the index of the last one)."""
        last = self.current_learning_iteration
        return 0 if last is None else last + 1

    def save(self, path: str, infos: dict | None = None) -> None:  # noqa: ARG002 (rsl-rl's name)
        n = self.completed
        if n == self._saved or self.logger.log_dir is None:
            return
        payload = self.make_payload()
        out = Path(self.logger.log_dir)
        if n % self.keep_every == 0 or n == self.end_iteration:
            save_checkpoint(out / f"model_{n}.pt", payload)
        save_checkpoint(out / "latest.pt", payload)
        self._saved = n

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        self.end_iteration = self.completed + num_learning_iterations
        torch.set_num_threads(1)
        # rsl-rl prints a report per iteration; TensorBoard and progress.csv hold the same numbers.
        with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
            super().learn(num_learning_iterations, init_at_random_ep_len)


class PursuitDistillationRunner(PursuitRunner, DistillationRunner):
    """rsl-rl's ``DistillationRunner`` (it refuses to learn before a teacher is loaded) with
    :class:`PursuitRunner`'s checkpoints."""


class TrainingRun:
    """One training run: the worlds, rsl-rl's runner, the curriculum, progress rows, checkpoints.

    Args:
        cfg: the configuration.
        out: the run directory (None: write nothing).
        resume: a checkpoint's payload to continue from (``load_checkpoint``), or None.
        quiet: no progress bars.
        stage: continue (or start) in this curriculum stage with an empty success history,
            instead of the checkpoint's stage and history.
        teacher: a distillation run's teacher as :func:`read_teacher` returned it (None: read
            ``cfg.teacher_checkpoint`` here).
        init: a new run's starting actor as :func:`read_init_actor` returned it (None: read
            ``cfg.init_actor`` here).
        rows: a new run's earlier demonstrations as :func:`read_rows` returned them (None: read
            ``cfg.bc_rows`` here).
    """

    def __init__(
        self,
        cfg: TrainConfig,
        out: Path | None,
        resume: dict[str, Any] | None = None,
        quiet: bool = False,
        stage: int | None = None,
        teacher: dict[str, Any] | None = None,
        init: dict[str, Any] | None = None,
        rows: Any = None,
    ) -> None:
        from psto_mj.training.vecenv import PursuitVecEnv

        passive_openmp()  # before the simulation workers start: they inherit it
        self.cfg, self.out, self.quiet = cfg, out, quiet
        rank = int(os.environ.get("RANK", "0"))
        world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = rank
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if world > 1 else "cpu"
        torch.set_num_threads(max(1, cfg.learner_threads))
        torch.manual_seed(cfg.seed + 1000 * rank)
        np.random.seed(cfg.seed + 1000 * rank)

        if cfg.algorithm == "distillation" and teacher is None:
            teacher = read_teacher(cfg.teacher_checkpoint)  # before the workers start: fails cleanly
        if resume is not None:
            init = None  # a resumed run's actor is the checkpoint's
        elif cfg.init_actor and init is None:
            init = read_init_actor(cfg.init_actor, cfg.actor)
        # What the anchor pulls the actor back to: the init actor, for a resumed run as well.
        anchor = None
        if cfg.anchor > 0:
            anchor = init if init is not None else read_init_actor(cfg.init_actor, cfg.actor)
        self.task = apply_overrides(TaskConfig(), cfg.task)
        self.curriculum = cfg.curriculum()
        if resume is not None:
            self.curriculum.load_state_dict(resume["curriculum"])
        if stage is not None:
            self.curriculum.load_state_dict({"stage": stage})
        # Earlier rows for the warm start, read before the workers start: a bad file fails cleanly.
        if resume is not None:
            rows = None  # a resumed run's warm start is done
        elif cfg.bc_rows and rows is None:
            rows = read_rows(cfg)
        # Resumed runs continue with fresh episodes: the world seeds move on with the iteration.
        seed = cfg.seed + 1000 * rank + (resume or {}).get("iteration", 0)
        self.env = PursuitVecEnv(
            cfg.num_envs,
            self.curriculum,
            cfg.task,
            cfg.workers,
            seed=seed,
            max_episode_steps=self.task.episode_steps,
            backend=cfg.worker_backend(),
            bootstrap_time_limit=cfg.bootstrap_time_limit,
        )
        log_dir = str(out) if (out is not None and rank == 0) else None
        if teacher is not None:
            self.teacher_info = teacher_provenance(cfg.teacher_checkpoint, teacher)
        else:  # a resumed run keeps the teacher it recorded; a new one may clone a policy file
            self.teacher_info = (resume or {}).get("teacher") or self._demonstrator()
        runner_class = PursuitDistillationRunner if teacher is not None else PursuitRunner
        teacher_actor = None if teacher is None else teacher["actor_cfg"]
        rsl_cfg = cfg.rsl_rl_cfg(self.task.pursuer_max_speed, teacher_actor)
        try:
            with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):  # rsl-rl prints the models
                self.runner = runner_class(
                    self.env,
                    rsl_cfg,
                    log_dir,
                    device,
                    self.checkpoint,
                    cfg.save_interval,
                )
        except (TypeError, KeyError, AttributeError, ValueError) as err:
            self.env.close()
            if raised_in(err, "rsl_rl"):
                raise library_mismatch("rsl-rl-lib", err) from err
            raise
        self.runner.iteration_callbacks.append(self._after_iteration)
        self.samples = 0
        self.wall = 0.0
        self._returns: deque[float] = deque(maxlen=100)
        self._progress: ProgressLog | None = None
        if resume is not None:
            load_into(self.runner.alg, resume)
            # A PPO or distillation optimiser carries the adaptive schedule's last rate (SAC has none).
            if cfg.schedule == "fixed" and cfg.algorithm != "sac":
                for group in self.runner.alg.optimizer.param_groups:
                    group["lr"] = cfg.learning_rate
                self.runner.alg.learning_rate = cfg.learning_rate
            done = int(resume["iteration"])
            self.runner.current_learning_iteration = done - 1 if done > 0 else None
            self.samples = int(resume.get("samples", 0))
            self.wall = float(resume.get("wall_time", 0.0))
        else:
            if teacher is not None:
                load_into(self.runner.alg, teacher)  # an actor's weights: rsl-rl loads them as the teacher
            # Whether the warm start runs is what the policy file's provenance reads back.
            warm = demonstrator_provenance(dataclasses.asdict(cfg)) is not None
            if init is not None:
                took_critic = load_actor_weights(self.runner.alg, init)
                if not quiet:
                    print(
                        f"actor from {cfg.init_actor or 'the init policy'}; critic "
                        f"{'from it too' if took_critic else 'untrained'}",
                        file=sys.stderr,
                    )
                if warm:  # only with rounds: the init actor is the clone they start from
                    self.warm_start(demonstrate=False, rows=rows)
            elif warm:
                self.warm_start(rows=rows)
            if isinstance(self.runner.alg, SAC) and (init is not None or warm):
                # rsl-rl's SAC explores with uniform actions until an actor is loaded through it.
                actor = self.runner.alg.get_policy().state_dict()
                self.runner.alg.load({"actor_state_dict": actor}, {"actor": True}, strict=True)
        if anchor is not None:
            alg = self.runner.alg
            alg.anchor_actor(widen_inputs(anchor["actor_state_dict"], alg.actor.state_dict()), cfg.anchor)

    def _demonstrator(self) -> dict[str, Any] | None:
        """A warm start that clones a policy file makes that policy the run's teacher."""
        from psto_mj.policies import split_speed_suffix

        cfg = self.cfg
        name, suffix = split_speed_suffix(cfg.bc_controller)
        demo = Path(name)
        used = cfg.bc_controller in cfg.stage_controllers()  # not when every stage has its own
        if used and cfg.bc_episodes > 0 and demo.suffix == ".pt" and demo.is_file():
            info = teacher_provenance(demo, read_teacher(demo))
            return {**info, "flown": suffix} if suffix else info  # PATH+full labelled at full speed
        return None

    @property
    def iteration(self) -> int:
        """PPO iterations completed (the index of the next one)."""
        return self.runner.completed

    def warm_start(self, demonstrate: bool = True, rows: Any = None) -> None:
        """Clone ``bc_controller`` into the actor (and fit the critic) before the first PPO iteration.

        ``demonstrate=False`` (an actor started with ``init_actor``): no demonstrator episodes and
        no first fit; the ``bc_dagger`` rounds start from the actor as it is. ``rows``: earlier
        demonstrations (``bc_rows``) that every fit includes.
        """
        from psto_mj.training.warm_start import ROWS_FILE, collect, merge, save_rows

        cfg = self.cfg
        t0 = time.time()
        stages = list(self.curriculum.stages[: cfg.warm_start_stages()])
        # On Ray the simulation actors hold the CPUs they need (idle now, but reserved): the
        # demonstrations, a few hundred episodes once, run on this machine's processes (their
        # seeds do not depend on where they run).
        workers = cfg.workers if cfg.backend == "local" else min(cfg.workers, os.cpu_count() or 1)
        task = cfg.demonstration_task()
        demos, stats = rows, {}
        if demonstrate:
            flown = collect(
                cfg.stage_controllers(),
                stages,
                cfg.bc_episodes,
                task,
                workers,
                cfg.seed,
                cfg.gamma,
                not self.quiet,
            )
            demos = flown if rows is None else merge([rows, flown])
            stats = self._clone(demos)
            stats["capture_rate"] = flown.outcomes.count("capture") / len(flown.outcomes)
        demos, rounds = self._dagger(demos, stages, task, workers)
        self.wall += time.time() - t0
        if not demonstrate:  # the last round's fit is the clone's
            stats = {k: v for k, v in rounds[-1].items() if k not in ("round", "capture_rate")}
            stats["init_actor"] = cfg.init_actor
        stats.update(samples=len(demos), seconds=round(time.time() - t0, 1), controller=cfg.bc_controller)
        if cfg.bc_stage_controllers:
            stats["stage_controllers"] = cfg.stage_controllers()
        if rows is not None:
            stats.update(rows_from=cfg.bc_rows, rows_loaded=len(rows))
        if rounds:
            stats["dagger"] = rounds
        if self.out is not None and self.rank == 0:
            (self.out / "warm_start.json").write_text(json.dumps(stats, indent=2))
            if cfg.bc_keep_rows:
                save_rows(demos, self.out / ROWS_FILE)

    def _dagger(self, demos: Any, stages: list, task: dict, workers: int) -> tuple[Any, list[dict]]:
        """``bc_dagger`` rounds: fly the clone, label with each stage's demonstrator, refit on everything
        (``demos`` None: on the rounds' rows alone)."""
        from psto_mj.policies import FULL_SPEED_SUFFIX
        from psto_mj.training.warm_start import collect, merge

        cfg, rounds = self.cfg, []
        flier = FULL_SPEED_SUFFIX if cfg.bc_full_speed else ""
        with tempfile.TemporaryDirectory() as tmp:
            actor = Path(tmp) / "actor.pt"
            for r in range(cfg.bc_dagger):
                save_checkpoint(actor, self.checkpoint())  # what the workers fly
                flown = collect(
                    str(actor) + flier,
                    stages,
                    cfg.bc_episodes,
                    task,
                    workers,
                    cfg.seed + 1 + r,
                    cfg.gamma,
                    not self.quiet,
                    labeler=cfg.stage_controllers(),
                )
                demos = flown if demos is None else merge([demos, flown])
                fit = self._clone(demos)
                rate = flown.outcomes.count("capture") / len(flown.outcomes)
                rounds.append({"round": r + 1, "capture_rate": rate, "samples": len(demos), **fit})
        return demos, rounds

    def _clone(self, demos: Any) -> dict[str, float]:
        from psto_mj.training.warm_start import clone

        cfg = self.cfg
        torch.set_num_threads(max(1, cfg.learner_threads))
        try:
            return clone(
                self.runner.alg,
                demos,
                cfg.bc_epochs,
                kappa=cfg.bc_kappa,
                seed=cfg.seed,
                progress=not self.quiet,
            )
        finally:
            torch.set_num_threads(1)

    def checkpoint(self) -> dict[str, Any]:
        """The payload of a checkpoint of the run as it stands."""
        return make_payload(
            self.runner.alg.save(),
            iteration=self.iteration,
            samples=self.samples,
            wall_time=self.wall,
            curriculum=self.curriculum,
            cfg=self.cfg,
            task=self.task,
            teacher=self.teacher_info,
        )

    def learn(self, iterations: int) -> None:
        """Run ``iterations`` more PPO iterations (Ctrl-C: latest.pt holds the last one completed)."""
        from tqdm import tqdm

        self._bar = tqdm(
            total=iterations, desc="train", unit="it", disable=self.quiet or self.rank != 0, mininterval=2.0
        )
        if self.out is not None and self.rank == 0:
            self._progress = ProgressLog(self.out, self.iteration)
        self._last = time.time()
        self._hold_actor(self.iteration)
        try:
            self.runner.learn(iterations)
        except KeyboardInterrupt:
            print(f"\ninterrupted: latest.pt holds iteration {self.iteration}", file=sys.stderr)
            raise
        finally:
            self._bar.close()
            if self._progress is not None:
                self._progress.close()
                self._progress = None

    def _after_iteration(self, runner: PursuitRunner, it: int, loss: dict, stats: dict) -> None:
        """rsl-rl's per-iteration callback: bookkeeping, progress row and bar."""
        now = time.time()
        total, self._last = now - self._last, now
        learn = runner.alg.update_seconds
        rollout = self.cfg.steps_per_env * self.cfg.num_envs
        self.samples += rollout
        self.wall += total
        episodes = self.env.pop_finished()
        self._returns.extend(ep["return"] for ep in episodes)
        row = progress_row(
            iteration=it,
            samples=self.samples,
            wall_time=self.wall,
            stage=self.curriculum.stage,
            curriculum_success_rate=self.curriculum.success_rate,
            # The stage's own episodes, as the curriculum counts them (not the replayed ones).
            outcomes=[ep["outcome"] for ep in episodes if not ep["replayed"]],
            returns=self._returns,
            collect=total - learn,
            learn=learn,
            rollout_samples=rollout,
            loss=loss,
            learning_rate=self.runner.alg.learning_rate,
            stats=stats,
        )
        if self._progress is not None:
            self._progress.write(row)
        self._hold_actor(it + 1)
        self._bar.update(1)
        self._bar.set_postfix(
            stage=row["stage"],
            sr=f"{row['success_rate']:.2f}",
            ret=f"{row['mean_return']:.1f}",
            fps=int(row["samples_per_s"]),
        )

    def _hold_actor(self, next_iteration: int) -> None:
        """Freeze the actor for the next update while the critic warms up (``critic_warmup``)."""
        if isinstance(self.runner.alg, (PursuitPPO, PursuitSAC)):
            self.runner.alg.freeze_actor = next_iteration < self.cfg.critic_warmup

    def close(self) -> None:
        self.env.close()


def read_rows(cfg: TrainConfig) -> Any:
    """``cfg.bc_rows``' demonstrations, checked against the rows the warm start's worlds make."""
    from psto_mj.training.warm_start import load_rows

    psto = apply_overrides(TaskConfig(), cfg.demonstration_task()).psto
    widths = {k: tuple(v.shape[1:]) for k, v in observation_example(psto).items()}
    return load_rows(Path(cfg.bc_rows), widths)


def train(
    cfg: TrainConfig,
    out: Path,
    resume: dict[str, Any] | None = None,
    quiet: bool = False,
    stage: int | None = None,
    teacher: dict[str, Any] | None = None,
    init: dict[str, Any] | None = None,
    rows: Any = None,
) -> Path:
    """Run training into ``out`` (see :class:`TrainingRun`); returns the exported ONNX policy's path."""
    out.mkdir(parents=True, exist_ok=True)
    run = TrainingRun(cfg, out, resume, quiet, stage, teacher, init, rows)
    try:
        if run.rank == 0:
            (out / "config.json").write_text(
                json.dumps({"train": dataclasses.asdict(cfg), "task": config_to_dict(run.task)}, indent=2)
            )
        remaining = cfg.iterations - run.iteration
        if remaining > 0:
            run.learn(remaining)
    finally:
        run.close()
    onnx_path = out / "policy.onnx"
    if run.rank == 0:
        LearnedPolicy(out / "latest.pt").export_onnx(onnx_path)
        plot_learning_curve(out)
    return onnx_path
