"""Train the PSTO policy with MAPPO on rsl-rl: ``python -m psto_mj.train --help``.

    python -m psto_mj.train --preset smoke --out runs/smoke          # minutes, checks the pipeline
    python -m psto_mj.train --preset default --out runs/default      # learns on a laptop CPU
    python -m psto_mj.train --resume runs/default                    # continue where it stopped

A run directory holds ``config.json`` (the resolved configuration), ``progress.csv`` (one row
per iteration), TensorBoard event files, checkpoints ``model_<iteration>.pt`` and
``latest.pt`` (written atomically: a killed run loses at most one save interval),
``policy.onnx`` (the final actor, with the encoder configuration in its metadata) and
``learning_curve.png``.

Scale-out: simulation runs in ``--workers`` processes on one machine; across GPUs and nodes,
launch with ``torchrun --nproc-per-node G -m psto_mj.train ...``: rsl-rl's NCCL data-parallel
PPO runs one learner per GPU (device ``cuda:$LOCAL_RANK``), every rank simulates its own
worlds with a seed offset by its rank, and only rank 0 writes logs and checkpoints.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import importlib.metadata
import json
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# Idle OpenMP threads should sleep, not spin: the learner shares the cores with simulation workers.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import torch  # noqa: E402
from rsl_rl.algorithms import PPO  # noqa: E402
from rsl_rl.runners import OnPolicyRunner  # noqa: E402

from psto_mj.policies.compat import library_mismatch, raised_in
from psto_mj.policies.learned import (
    CHECKPOINT_FORMAT,
    DEFAULT_ACTOR_CFG,
    LearnedPolicy,
    PolicyLoadError,
    beta_distribution_cfg,
    save_checkpoint,
)
from psto_mj.tasks.config import TaskConfig, apply_overrides, config_to_dict
from psto_mj.training.curriculum import DEFAULT_STAGES, Curriculum, Stage


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as config.json and in every checkpoint)."""

    preset: str = "default"
    num_envs: int = 48
    """rsl-rl environments = agent rows (worlds x pursuers); a multiple of 12 for teams of 2, 3, 4."""
    workers: int = 2
    """Simulation processes (0: simulate in the learner's process)."""
    iterations: int = 2000
    steps_per_env: int = 64
    """Rollout length per iteration (policy steps per row)."""
    save_interval: int = 25
    seed: int = 0
    learning_rate: float = 3e-4
    epochs: int = 4
    mini_batches: int = 4
    clip: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    entropy_coef: float = 0.003
    value_loss_coef: float = 1.0
    desired_kl: float = 0.01
    schedule: str = "adaptive"
    """Learning-rate schedule: ``adaptive`` (rsl-rl's KL-driven one, towards ``desired_kl``) or
    ``fixed`` (``learning_rate`` throughout; also on ``--resume``, overriding the saved optimiser's)."""
    max_grad_norm: float = 1.0
    clipped_value_loss: bool = False
    """PPO's value clipping (rsl-rl's default): keeps each value within ``clip`` of the rollout's per
    update, which with returns of +-30 lets the critic move 0.2 per iteration; off by default."""
    mixed_precision: bool = False
    """bf16 autocast in the update (faster on CPUs with AMX; check the PPO ratios if you turn it on)."""
    learner_threads: int = 2
    actor: dict = field(default_factory=lambda: json.loads(json.dumps(DEFAULT_ACTOR_CFG)))
    critic_hidden: tuple[int, ...] = (256, 256)
    advance_at: float = 0.75
    window: int = 200
    min_episodes: int = 200
    stages: tuple[dict, ...] = tuple(dataclasses.asdict(s) for s in DEFAULT_STAGES)
    task: dict = field(default_factory=lambda: {"randomization": {"enabled": True}})
    """TaskConfig overrides for training (domain randomisation on)."""
    bc_controller: str = "angelani"
    """Heuristic cloned into the actor before PPO (psto_mj.training.warm_start); "" for none."""
    bc_episodes: int = 300
    """Demonstration episodes for the warm start (0: no warm start)."""
    bc_epochs: int = 8
    bc_stages: int = 5
    """The demonstrations cycle through the first ``bc_stages`` curriculum stages."""

    def __post_init__(self) -> None:
        for name in ("num_envs", "iterations", "steps_per_env", "save_interval", "epochs", "mini_batches"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(
                    f"TrainConfig.{name} must be a positive integer, got {getattr(self, name)!r}"
                )
        for name in ("clipped_value_loss", "mixed_precision"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"TrainConfig.{name} must be true or false, got {getattr(self, name)!r}")
        if self.workers < 0:
            raise ValueError(f"TrainConfig.workers must be >= 0, got {self.workers}")
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"TrainConfig.schedule must be 'adaptive' or 'fixed', got {self.schedule!r}")
        if (self.num_envs * self.steps_per_env) % self.mini_batches:
            raise ValueError("num_envs x steps_per_env must be divisible by mini_batches")
        self.curriculum()  # validates the stages
        apply_overrides(TaskConfig(), self.task)  # validates the task overrides

    def curriculum(self) -> Curriculum:
        stages = tuple(
            Stage(**{**s, "speed": tuple(s["speed"]), "obstacles": tuple(s["obstacles"])})
            for s in self.stages
        )
        return Curriculum(stages, self.advance_at, self.window, self.min_episodes)

    def rsl_rl_cfg(self, max_speed: float) -> dict[str, Any]:
        """The runner configuration rsl-rl 6.x reads."""
        return {
            "num_steps_per_env": self.steps_per_env,
            # rsl-rl asks PursuitRunner to save after every iteration (latest.pt); PursuitRunner keeps
            # model_<N>.pt every TrainConfig.save_interval iterations.
            "save_interval": 1,
            "obs_groups": {"actor": ["psto", "proprio"], "critic": ["critic"]},
            "check_for_nan": True,
            "logger": "tensorboard",
            "algorithm": {
                "class_name": "psto_mj.train:PursuitPPO",
                "learner_threads": self.learner_threads,
                "learning_rate": self.learning_rate,
                "num_learning_epochs": self.epochs,
                "num_mini_batches": self.mini_batches,
                "clip_param": self.clip,
                "gamma": self.gamma,
                "lam": self.lam,
                "entropy_coef": self.entropy_coef,
                "value_loss_coef": self.value_loss_coef,
                "desired_kl": self.desired_kl,
                "schedule": self.schedule,
                "max_grad_norm": self.max_grad_norm,
                "use_clipped_value_loss": self.clipped_value_loss,
                "use_mixed_precision": self.mixed_precision,
            },
            "actor": {
                "class_name": "psto_mj.policies.actor:PSTOActor",
                **self.actor,
                "distribution_cfg": beta_distribution_cfg(max_speed),
            },
            "critic": {
                "class_name": "MLPModel",
                "hidden_dims": list(self.critic_hidden),
                "activation": "elu",
                "obs_normalization": True,
            },
        }


PRESETS: dict[str, dict[str, Any]] = {
    # Minutes on 2 cores: checks that everything runs end to end (does not learn much).
    "smoke": {
        "num_envs": 12,
        "workers": 2,
        "iterations": 30,
        "steps_per_env": 32,
        "save_interval": 10,
        "epochs": 2,
        "mini_batches": 2,
        "window": 20,
        "min_episodes": 20,
        "bc_episodes": 4,
        "bc_epochs": 1,
    },
    # Learns on a laptop CPU in hours (see README for its curve).
    "default": {},
    # The paper's scale (1024 environments on a GPU in OmniDrones); use with many workers / torchrun.
    "paper": {
        "num_envs": 1032,
        "workers": 16,
        "iterations": 5000,
        "steps_per_env": 32,
        "mini_batches": 8,
        "window": 1000,
        "min_episodes": 2000,
    },
}


def make_config(preset: str, **overrides: Any) -> TrainConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    values = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return TrainConfig(preset=preset, **values)


# ------------------------------------------------------------------------------------------ checkpoints
BEFORE_OPTION: dict[str, Any] = {"schedule": "adaptive", "clipped_value_loss": True}
"""How training behaved before each of these TrainConfig fields existed."""
TUPLE_FIELDS = ("critic_hidden", "stages")
"""TrainConfig fields that are tuples (JSON, in config.json, checkpoints and --set, has lists)."""


def parse_settings(items: list[str]) -> dict[str, Any]:
    """``["key=value", ...]`` from ``--set`` as TrainConfig overrides (values parsed as JSON)."""
    fields = {f.name for f in dataclasses.fields(TrainConfig)} - {"preset"}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(
                f"--set {item!r}: expected KEY=VALUE with KEY one of {', '.join(sorted(fields))}"
            )
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text  # bare strings: --set schedule=fixed
        out[key] = tuple(value) if key in TUPLE_FIELDS and isinstance(value, list) else value
    return out


def config_from_checkpoint(saved: dict[str, Any], **overrides: Any) -> TrainConfig:
    """The TrainConfig a checkpoint recorded (``train_config``), with ``overrides`` (None: keep)."""
    # Options added after a checkpoint was written take the value that checkpoint was trained with.
    values = {**BEFORE_OPTION, **saved}
    values.update({name: tuple(saved[name]) for name in TUPLE_FIELDS})
    values.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig(**values)


def load_checkpoint(path: str | Path) -> tuple[dict[str, Any], Path]:
    """A training checkpoint by file or run directory (its latest.pt), validated."""
    path = Path(path)
    if path.is_dir():
        path = path / "latest.pt"
    if not path.is_file():
        raise PolicyLoadError(f"checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise PolicyLoadError(f"{path} is not a readable checkpoint (corrupt or truncated?): {err}") from err
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT or "train_config" not in data:
        raise PolicyLoadError(f"{path} is not a psto_mj training checkpoint")
    return data, path


class PursuitPPO(PPO):
    """rsl-rl's PPO with the thread policy of a shared 2-core machine.

    The rollout runs on one torch thread: batch inference of a few dozen rows is fastest there,
    and OpenMP threads that spin while the simulation workers hold the cores cost 100x (measured).
    The update gets ``learner_threads``. ``update_seconds`` is the last update's wall time.
    """

    def __init__(self, *args: Any, learner_threads: int = 1, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.learner_threads = max(1, int(learner_threads))
        self.update_seconds = 0.0

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        t0 = time.perf_counter()
        torch.set_num_threads(self.learner_threads)
        try:
            return super().update()
        finally:
            torch.set_num_threads(1)
            self.update_seconds = time.perf_counter() - t0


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


class _Run:
    """One training run: the worlds, rsl-rl's runner, the curriculum, progress rows, checkpoints."""

    def __init__(
        self, cfg: TrainConfig, out: Path | None, resume: dict[str, Any] | None, quiet: bool
    ) -> None:
        from psto_mj.training.vecenv import PursuitVecEnv

        self.cfg, self.out, self.quiet = cfg, out, quiet
        rank = int(os.environ.get("RANK", "0"))
        world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = rank
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if world > 1 else "cpu"
        torch.set_num_threads(max(1, cfg.learner_threads))
        torch.manual_seed(cfg.seed + 1000 * rank)
        np.random.seed(cfg.seed + 1000 * rank)

        self.task = apply_overrides(TaskConfig(), cfg.task)
        self.curriculum = cfg.curriculum()
        if resume is not None:
            self.curriculum.load_state_dict(resume["curriculum"])
        # Resumed runs continue with fresh episodes: the world seeds move on with the iteration.
        seed = cfg.seed + 1000 * rank + (resume or {}).get("iteration", 0)
        self.env = PursuitVecEnv(
            cfg.num_envs,
            self.curriculum,
            cfg.task,
            cfg.workers,
            seed=seed,
            max_episode_steps=self.task.episode_steps,
        )
        log_dir = str(out) if (out is not None and rank == 0) else None
        try:
            with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):  # rsl-rl prints the models
                self.runner = PursuitRunner(
                    self.env,
                    cfg.rsl_rl_cfg(self.task.pursuer_max_speed),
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
        if resume is not None:
            try:
                self.runner.alg.load(resume, None, strict=True)
            except (RuntimeError, KeyError, ValueError) as err:
                raise PolicyLoadError(
                    f"the checkpoint does not fit this configuration's networks (another architecture?): "
                    f"{str(err).splitlines()[0]}"
                ) from err
            if cfg.schedule == "fixed":  # the loaded optimiser carries the adaptive schedule's last rate
                for group in self.runner.alg.optimizer.param_groups:
                    group["lr"] = cfg.learning_rate
                self.runner.alg.learning_rate = cfg.learning_rate
            done = int(resume["iteration"])
            self.runner.current_learning_iteration = done - 1 if done > 0 else None
            self.samples = int(resume.get("samples", 0))
            self.wall = float(resume.get("wall_time", 0.0))
        elif cfg.bc_episodes > 0 and cfg.bc_controller:
            self.warm_start()

    @property
    def iteration(self) -> int:
        """PPO iterations completed (the index of the next one)."""
        return self.runner.completed

    def warm_start(self) -> None:
        """Clone ``bc_controller`` into the actor (and fit the critic) before the first PPO iteration."""
        from psto_mj.training.warm_start import clone, collect

        cfg = self.cfg
        t0 = time.time()
        stages = list(self.curriculum.stages[: max(1, cfg.bc_stages)])
        demos = collect(
            cfg.bc_controller,
            stages,
            cfg.bc_episodes,
            cfg.task,
            cfg.workers,
            cfg.seed,
            cfg.gamma,
            progress=not self.quiet,
        )
        torch.set_num_threads(max(1, cfg.learner_threads))
        stats = clone(self.runner.alg, demos, cfg.bc_epochs, seed=cfg.seed, progress=not self.quiet)
        self.wall += time.time() - t0
        stats.update(
            samples=len(demos),
            seconds=round(time.time() - t0, 1),
            controller=cfg.bc_controller,
            capture_rate=demos.outcomes.count("capture") / len(demos.outcomes),
        )
        if self.out is not None and self.rank == 0:
            (self.out / "warm_start.json").write_text(json.dumps(stats, indent=2))

    def checkpoint(self) -> dict[str, Any]:
        payload = self.runner.alg.save()
        payload.update(  # "iteration": PPO iterations completed (the next one to run)
            format=CHECKPOINT_FORMAT,
            iter=self.iteration,
            iteration=self.iteration,
            samples=self.samples,
            wall_time=self.wall,
            stage=self.curriculum.stage,
            curriculum=self.curriculum.state_dict(),
            actor_cfg=self.cfg.actor,
            psto=dataclasses.asdict(self.task.psto),
            max_speed=self.task.pursuer_max_speed,
            task=config_to_dict(self.task),
            train_config=dataclasses.asdict(self.cfg),
            library={"rsl-rl-lib": _version("rsl-rl-lib"), "torch": torch.__version__},
        )
        return payload

    def learn(self, iterations: int) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=iterations, desc="train", unit="it", disable=self.quiet or self.rank != 0, mininterval=2.0
        )
        self._progress_file = None
        self._progress = self._progress_writer()
        self._last = time.time()
        try:
            self.runner.learn(iterations)
        except KeyboardInterrupt:
            print(f"\ninterrupted: latest.pt holds iteration {self.iteration}", file=sys.stderr)
            raise
        finally:
            self._bar.close()
            if self._progress_file is not None:
                self._progress_file.close()

    def _after_iteration(self, runner: PursuitRunner, it: int, loss: dict, stats: dict) -> None:
        """rsl-rl's per-iteration callback: bookkeeping, progress row and bar."""
        now = time.time()
        total, self._last = now - self._last, now
        learn = runner.alg.update_seconds
        self.samples += self.cfg.steps_per_env * self.cfg.num_envs
        self.wall += total
        episodes = self.env.pop_finished()
        self._returns.extend(ep["return"] for ep in episodes)
        row = self._row(it, [ep["outcome"] for ep in episodes], total - learn, learn, loss)
        if self._progress is not None:
            self._progress.writerow(row)
            self._progress_file.flush()
        self._bar.update(1)
        self._bar.set_postfix(
            stage=row["stage"],
            sr=f"{row['success_rate']:.2f}",
            ret=f"{row['mean_return']:.1f}",
            fps=int(row["samples_per_s"]),
        )

    def _progress_writer(self) -> csv.DictWriter | None:
        """progress.csv for appending; rows of iterations after the checkpoint resumed from (a run
        killed between a row and its checkpoint) are dropped first, so each iteration appears once."""
        if self.out is None or self.rank != 0:
            return None
        path = self.out / "progress.csv"
        rows = []
        if path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) < self.iteration]
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=PROGRESS_FIELDS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(path)
        self._progress_file = open(path, "a", newline="")  # noqa: SIM115 (open for the whole run)
        return csv.DictWriter(self._progress_file, fieldnames=PROGRESS_FIELDS)

    def _row(self, it: int, outcomes: list[str], collect: float, learn: float, loss: dict) -> dict[str, Any]:
        n = len(outcomes)
        return {
            "iteration": it,
            "samples": self.samples,
            "wall_time": round(self.wall, 2),
            "stage": self.curriculum.stage,
            "episodes": n,
            "success_rate": outcomes.count("capture") / n if n else float("nan"),
            "collision_rate": outcomes.count("collision") / n if n else float("nan"),
            "curriculum_success_rate": round(self.curriculum.success_rate, 4),
            "mean_return": float(np.mean(self._returns)) if self._returns else float("nan"),
            "collect_s": round(collect, 3),
            "learn_s": round(learn, 3),
            "samples_per_s": self.cfg.steps_per_env * self.cfg.num_envs / max(collect + learn, 1e-9),
            "value_loss": loss.get("value", float("nan")),
            # rsl-rl 6 reports the entropy *loss* (-entropy); the column keeps the entropy itself.
            "entropy": -loss.get("entropy", float("nan")),
            "learning_rate": self.runner.alg.learning_rate,
        }

    def close(self) -> None:
        self.env.close()


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


PROGRESS_FIELDS = [
    "iteration",
    "samples",
    "wall_time",
    "stage",
    "episodes",
    "success_rate",
    "collision_rate",
    "curriculum_success_rate",
    "mean_return",
    "collect_s",
    "learn_s",
    "samples_per_s",
    "value_loss",
    "entropy",
    "learning_rate",
]


def plot_learning_curve(run_dir: Path) -> Path | None:
    """``run_dir``/learning_curve.png from its progress.csv (see :func:`plot_progress`)."""
    path = run_dir / "progress.csv"
    if not path.exists():
        return None
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    return plot_progress(rows, run_dir / "learning_curve.png")


def plot_progress(
    rows: list[dict[str, str]],
    out: Path,
    events: dict[int, str] | None = None,
    title: str = "PSTO training",
) -> Path:
    """Success rate and return against samples from progress.csv rows, curriculum stages shaded.

    ``events`` maps iterations to labels drawn as vertical lines (e.g. the shipped checkpoint).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([float(r["samples"]) for r in rows]) / 1e6
    sr = np.array([float(r["success_rate"]) for r in rows])
    ret = np.array([float(r["mean_return"]) for r in rows])
    stage = np.array([int(r["stage"]) for r in rows])

    def smooth(v: np.ndarray, k: int = 10) -> np.ndarray:
        # Iterations without a finished episode (NaN) are skipped, not counted as zero.
        if len(v) < k:
            return v
        ok = np.isfinite(v)
        total = np.convolve(np.where(ok, v, 0.0), np.ones(k), mode="same")
        count = np.convolve(ok.astype(float), np.ones(k), mode="same")
        return np.divide(total, count, out=np.full_like(total, np.nan), where=count > 0)

    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a.plot(x, sr, ".", alpha=0.25, color="tab:blue")
    a.plot(x, smooth(sr), color="tab:blue", label="capture rate (training episodes)")
    a.set_ylabel("success rate")
    a.set_ylim(0, 1)
    b.plot(x, ret, color="tab:green")
    b.set_ylabel("mean episode return")
    b.set_xlabel("agent-steps (millions)")
    for ax in (a, b):
        for s in np.unique(stage):
            xs = x[stage == s]
            ax.axvspan(xs.min(), xs.max(), color=f"C{s % 10}", alpha=0.06)
    iterations = np.array([int(r["iteration"]) for r in rows])
    for it, label in (events or {}).items():
        at = x[np.searchsorted(iterations, it).clip(0, len(x) - 1)]
        for ax in (a, b):
            ax.axvline(at, color="0.3", linestyle="--", linewidth=0.8)
        a.annotate(label, (at, 0.98), rotation=90, fontsize=7, ha="right", va="top")
    a.set_title(f"{title} (shaded: curriculum stages)")
    a.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def train(cfg: TrainConfig, out: Path, resume: dict[str, Any] | None = None, quiet: bool = False) -> Path:
    """Run training into ``out``; returns the path of the exported ONNX policy."""
    out.mkdir(parents=True, exist_ok=True)
    run = _Run(cfg, out, resume, quiet)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default: default)")
    parser.add_argument("--out", default=None, help="run directory (default: runs/<preset>)")
    parser.add_argument("--resume", default=None, help="checkpoint or run directory to continue from")
    parser.add_argument("--seed", type=int, default=None, help="seed (default: 0)")
    parser.add_argument(
        "--num-envs", type=int, default=None, help="agent rows (worlds x pursuers), multiple of 12"
    )
    parser.add_argument("--iterations", type=int, default=None, help="total PPO iterations")
    parser.add_argument("--workers", type=int, default=None, help="simulation processes (0: in-process)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any TrainConfig field, e.g. --set schedule=fixed --set learning_rate=1e-4 (repeatable)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    resume = None
    try:
        flags = {
            "seed": args.seed,
            "num_envs": args.num_envs,
            "iterations": args.iterations,
            "workers": args.workers,
        }
        overrides = {**parse_settings(args.set), **{k: v for k, v in flags.items() if v is not None}}
        if args.resume:
            resume, ckpt = load_checkpoint(args.resume)
            saved = resume["train_config"]
            cfg = config_from_checkpoint(saved, preset=args.preset, **overrides)
            if cfg.actor != saved["actor"]:
                raise PolicyLoadError("the checkpoint's actor architecture differs from the configuration")
            out = Path(args.out) if args.out else ckpt.parent
        else:
            cfg = make_config(args.preset or "default", **overrides)
            out = Path(args.out) if args.out else Path("runs") / cfg.preset
    except (ValueError, PolicyLoadError) as err:
        parser.error(str(err))
    onnx_path = train(cfg, out, resume, quiet=args.quiet)
    print(f"{out}: checkpoint latest.pt, policy {onnx_path.name}, curve learning_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
