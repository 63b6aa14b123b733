"""The training configuration: :class:`TrainConfig`, its presets and its ``--set`` overrides.

A :class:`TrainConfig` is everything a run depends on; it is saved as ``config.json`` and in
every checkpoint (``train_config``), and :func:`config_from_checkpoint` rebuilds it from there,
with :data:`BEFORE_OPTION` standing in for fields that did not exist when a checkpoint was written.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from psto_mj.cli import parse_assignments
from psto_mj.evaluation.parallel import BACKENDS, Backend
from psto_mj.policies.architectures import (
    DEFAULT_ACTOR_CFG,
    DEFAULT_BASELINE_CFGS,
    DEFAULT_TEACHER_CFG,
    actor_head,
    actor_kind,
    actor_obs_groups,
    rsl_actor_cfg,
)
from psto_mj.policies.policy_files import demonstrator_provenance
from psto_mj.tasks.config import TaskConfig, apply_overrides
from psto_mj.training.curriculum import DEFAULT_STAGES, Curriculum, Stage
from psto_mj.validation import check_bool, check_choice, check_int, check_real, fail

SCHEDULES = ("adaptive", "fixed")
ALGORITHMS = ("ppo", "distillation", "sac")
PPO_CLASS = "psto_mj.training.algorithms:PursuitPPO"
"""rsl-rl builds the algorithm from this ``module:class`` path."""
DISTILLATION_CLASS = "psto_mj.training.algorithms:PursuitDistillation"
SAC_CLASS = "psto_mj.training.algorithms:PursuitSAC"


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as config.json and in every checkpoint)."""

    preset: str = "default"
    algorithm: str = "ppo"
    """``ppo`` (reinforcement learning of ``actor``), ``sac`` (rsl-rl's off-policy Soft
    Actor-Critic, from a replay buffer; the actor needs ``head`` ``gaussian``) or
    ``distillation`` (DAgger: ``actor`` is the student, it acts, and the frozen
    ``teacher_checkpoint``'s actor labels every visited state)."""
    teacher_checkpoint: str = ""
    """The teacher of a distillation run: a checkpoint or slim policy file."""
    init_actor: str = ""
    """A new run's actor (a distillation run's student) starts from this policy file's weights
    (a checkpoint or slim policy of the same architecture), e.g. the shipped policy; "" for none.
    It replaces the warm start's demonstrations and first fit: with ``bc_dagger`` rounds they
    start from this actor (it flies, ``bc_controller`` labels), without them there is no warm start."""
    gradient_length: int = 16
    """Distillation: rollout steps whose behaviour losses are summed per gradient step."""
    num_envs: int = 48
    """rsl-rl environments = agent rows (worlds x pursuers); a multiple of 12 for teams of 2, 3, 4."""
    workers: int = 2
    """Simulation processes (0: simulate in the learner's process)."""
    backend: str = "local"
    """Where the simulation workers run: ``local`` processes, or ``ray`` actors (``ray_address``)."""
    ray_address: str = ""
    """The Ray cluster's head (``host:port`` or ``auto``); "" starts a local Ray instance."""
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
    bootstrap_time_limit: bool = False
    """Let rsl-rl bootstrap the value at the task's time limit, as if the episode were cut short
    (:class:`~psto_mj.training.vecenv.PursuitVecEnv`). Off: the time limit is the terminal state
    it is (the critic observes the time; the limit pays its own penalty); on, the value of the
    last state diverges towards ``r / (1 - gamma)``, which runs before this option had."""
    sac_updates: int = 16
    """SAC: gradient steps per iteration (each on ``sac_batch`` replayed transitions)."""
    sac_batch: int = 1024
    sac_warmup: int = 10_000
    """SAC: transitions collected before the first update (with random actions, unless the actor
    was warm-started, initialised or resumed)."""
    sac_buffer: int = 1_000_000
    """SAC: replay buffer capacity in transitions (agent rows); the oldest are replaced."""
    sac_actor_learning_rate: float | None = None
    """SAC: the actor's learning rate (None: ``learning_rate``, which the critics and the
    temperature use). Slower than the critics', the actor moves only once they rank its actions."""
    sac_alpha: float = 0.01
    """SAC: the entropy temperature it starts from (it then adapts towards ``sac_entropy_std``)."""
    sac_entropy_std: float = 0.15
    """SAC: the target entropy, as the standard deviation (before squashing) of a Gaussian with
    that entropy. Lower asks for a more deterministic actor: a clone's spread is about 0.35."""
    mixed_precision: bool = False
    """bf16 autocast in the update (faster on CPUs with AMX; check the PPO ratios if you turn it on)."""
    learner_threads: int = 2
    actor: dict = field(default_factory=lambda: json.loads(json.dumps(DEFAULT_ACTOR_CFG)))
    critic_hidden: tuple[int, ...] = (256, 256)
    advance_at: float = 0.75
    window: int = 200
    min_episodes: int = 200
    replay: float = 0.0
    """Share of episodes drawn from earlier curriculum stages of the current team size (they
    keep practising what was learned there; only the current stage's episodes advance it)."""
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
    bc_stage_controllers: tuple[str, ...] = ()
    """One demonstrator per warm-start stage (the first ``bc_stages``), flying and labelling that
    stage's episodes in place of ``bc_controller`` ("" keeps it): a slow planner's labels where
    teams are large, say, and a policy file's elsewhere. () for ``bc_controller`` everywhere."""
    bc_task: dict | None = None
    """TaskConfig overrides of the demonstration worlds (None: ``task``'s). The teacher trains
    without LiDAR but clones a heuristic that needs it to see obstacles."""
    bc_kappa: float = 8.0
    """Concentration (alpha + beta) the warm start holds the actor's Beta head near: 8 gives a
    sampling spread of 0.27 m/s per axis at 0.8 m/s, 30 about 0.14 m/s."""
    bc_dagger: int = 0
    """DAgger rounds after the warm start's cloning: each flies ``bc_episodes`` episodes with the
    cloned actor, labels every visited state with ``bc_controller`` and refits on all the
    demonstrations so far (the clone learns to recover from its own mistakes)."""
    bc_full_speed: bool = False
    """The clone flies its DAgger rounds at the speed limit, in the directions it chooses (as
    ``PATH+full`` does in evaluation), so it visits the states it will meet when flown so."""
    bc_rows: str = ""
    """A demonstrations file (a run's ``demonstrations.npz``, see ``bc_keep_rows``) whose rows the
    warm start's fits start from: its demonstrations and DAgger rounds add to them, so a run that
    continues a clone (``init_actor``) refits on its predecessor's rows as well. "" for none."""
    bc_keep_rows: bool = False
    """Write every row of the warm start (with ``bc_rows``' own) to ``demonstrations.npz`` in the
    run folder, about 3 kB a row (2 GB for the shipped student's 658 k), for a later ``bc_rows``."""
    anchor: float = 0.0
    """PPO from ``init_actor``: after every optimiser step, move the actor's weights this share
    of the way back to the init actor's (0: off). Bounds how far PPO can carry a distilled
    student from its weights, to about ``learning_rate / anchor`` per parameter."""
    critic_warmup: int = 0
    """PPO iterations at the start of a run in which only the critic learns. A critic fitted to
    a demonstrator's returns misjudges the sampling policy's, and its advantages unlearn the
    clone: the pincer's clone fell from 55 to 15-25 % captures at 1.6 m/s within 25-50
    iterations without a warm-up (measured)."""

    def __post_init__(self) -> None:
        owner = "TrainConfig"
        for name in ("num_envs", "iterations", "steps_per_env", "save_interval", "epochs", "mini_batches"):
            check_int(owner, name, getattr(self, name), lo=1)
        check_int(owner, "workers", self.workers, lo=0)
        check_choice(owner, "backend", self.backend, BACKENDS)
        if not isinstance(self.ray_address, str):
            fail(owner, "ray_address", "a string (host:port, auto, or empty)", self.ray_address)
        if self.backend == "ray" and self.workers < 1:
            requirement = "an integer >= 1 with backend 'ray' (its actors simulate the worlds)"
            fail(owner, "workers", requirement, self.workers)
        check_bool(owner, "clipped_value_loss", self.clipped_value_loss)
        check_bool(owner, "mixed_precision", self.mixed_precision)
        check_bool(owner, "bootstrap_time_limit", self.bootstrap_time_limit)
        check_choice(owner, "schedule", self.schedule, SCHEDULES)
        check_choice(owner, "algorithm", self.algorithm, ALGORITHMS)
        check_int(owner, "gradient_length", self.gradient_length, lo=1)
        for name in ("sac_updates", "sac_batch", "sac_buffer"):
            check_int(owner, name, getattr(self, name), lo=1)
        check_int(owner, "sac_warmup", self.sac_warmup, lo=0)
        check_real(owner, "sac_alpha", self.sac_alpha, 0.0, 10.0, lo_open=True)
        if self.sac_actor_learning_rate is not None:
            check_real(owner, "sac_actor_learning_rate", self.sac_actor_learning_rate, 0.0, 1.0, lo_open=True)
        check_real(owner, "sac_entropy_std", self.sac_entropy_std, 0.0, 5.0, lo_open=True)
        if self.sac_warmup > self.sac_buffer:
            fail(owner, "sac_warmup", f"at most sac_buffer ({self.sac_buffer})", self.sac_warmup)
        if self.algorithm == "sac" and actor_head(self.actor) != "gaussian":
            fail(
                owner,
                "actor",
                "an actor with head 'gaussian' for SAC (--preset teacher_sac has one)",
                self.actor,
            )
        check_int(owner, "critic_warmup", self.critic_warmup, lo=0)
        check_int(owner, "bc_dagger", self.bc_dagger, lo=0)
        check_real(owner, "bc_kappa", self.bc_kappa, 2.0, 1000.0, lo_open=True)
        check_bool(owner, "bc_keep_rows", self.bc_keep_rows)
        check_bool(owner, "bc_full_speed", self.bc_full_speed)
        stages = self.warm_start_stages()
        bad = not isinstance(self.bc_stage_controllers, tuple) or not all(
            isinstance(c, str) for c in self.bc_stage_controllers
        )
        if bad or len(self.bc_stage_controllers) not in (0, stages):
            requirement = (
                f"empty or {stages} demonstrator specs, one per warm-start stage ('' for bc_controller)"
            )
            fail(owner, "bc_stage_controllers", requirement, self.bc_stage_controllers)
        if not isinstance(self.bc_rows, str):
            fail(owner, "bc_rows", "a demonstrations file's path or empty", self.bc_rows)
        if (self.bc_rows or self.bc_keep_rows) and demonstrator_provenance(dataclasses.asdict(self)) is None:
            name, value = ("bc_rows", self.bc_rows) if self.bc_rows else ("bc_keep_rows", True)
            requirement = (
                "unset unless the warm start runs "
                "(bc_episodes > 0, a bc_controller, bc_dagger > 0 with init_actor)"
            )
            fail(owner, name, requirement, value)
        if self.algorithm == "distillation" and not self.teacher_checkpoint:
            fail(owner, "teacher_checkpoint", "a policy file for distillation (--teacher PATH)", "")
        check_real(owner, "anchor", self.anchor, 0.0, 1.0, hi_open=True)
        if self.anchor > 0 and (self.algorithm != "ppo" or not self.init_actor):
            requirement = "0 unless PPO starts from an init actor (--init PATH), the weights it pulls back to"
            fail(owner, "anchor", requirement, self.anchor)
        if self.preset == "finetune" and not self.init_actor:
            fail(owner, "init_actor", "the distilled student to fine-tune (--init PATH)", "")
        if (self.num_envs * self.steps_per_env) % self.mini_batches:
            rollout = self.num_envs * self.steps_per_env
            fail(
                owner, "mini_batches", f"a divisor of num_envs x steps_per_env ({rollout})", self.mini_batches
            )
        actor_kind(self.actor)  # validates the actor's kind
        actor_head(self.actor)
        self.curriculum()  # validates the stages
        apply_overrides(TaskConfig(), self.task)  # validates the task overrides
        if self.bc_task is not None:
            apply_overrides(TaskConfig(), self.bc_task)

    def warm_start_stages(self) -> int:
        """How many curriculum stages the warm start's episodes cycle through."""
        return min(max(1, self.bc_stages), len(self.stages))

    def stage_controllers(self) -> list[str]:
        """The demonstrator of each warm-start stage's episodes."""
        given = [c or self.bc_controller for c in self.bc_stage_controllers]
        return given or [self.bc_controller] * self.warm_start_stages()

    def demonstration_task(self) -> dict:
        """TaskConfig overrides of the warm start's worlds: ``bc_task``, else ``task``."""
        return self.task if self.bc_task is None else self.bc_task

    def worker_backend(self) -> Backend:
        """Where the simulation workers run."""
        return Backend(self.backend, self.ray_address or None)

    def curriculum(self) -> Curriculum:
        stages = tuple(
            Stage(**{**s, "speed": tuple(s["speed"]), "obstacles": tuple(s["obstacles"])})
            for s in self.stages
        )
        return Curriculum(stages, self.advance_at, self.window, self.min_episodes, self.replay)

    def rsl_rl_cfg(self, max_speed: float, teacher_actor: dict[str, Any] | None = None) -> dict[str, Any]:
        """The runner configuration rsl-rl 6.x reads (``teacher_actor``: the teacher's
        ``actor_cfg``, for distillation)."""
        common = {
            "num_steps_per_env": self.steps_per_env,
            # rsl-rl asks PursuitRunner to save after every iteration (latest.pt); PursuitRunner keeps
            # model_<N>.pt every TrainConfig.save_interval iterations.
            "save_interval": 1,
            "check_for_nan": True,
            "logger": "tensorboard",
        }
        if self.algorithm == "distillation":
            if teacher_actor is None:
                raise ValueError("a distillation run needs the teacher's actor configuration")
            return {
                **common,
                "obs_groups": {
                    "student": actor_obs_groups(self.actor),
                    "teacher": actor_obs_groups(teacher_actor),
                },
                "algorithm": {
                    "class_name": DISTILLATION_CLASS,
                    "learner_threads": self.learner_threads,
                    "num_learning_epochs": self.epochs,
                    "gradient_length": self.gradient_length,
                    "learning_rate": self.learning_rate,
                    "max_grad_norm": self.max_grad_norm,
                    "loss_type": "mse",
                    "use_mixed_precision": self.mixed_precision,
                },
                "student": rsl_actor_cfg(self.actor, max_speed),
                "teacher": rsl_actor_cfg(teacher_actor, max_speed),
            }
        # PPO's value and SAC's Q critics both read global_state through rsl-rl's MLP models.
        common["obs_groups"] = {"actor": actor_obs_groups(self.actor), "critic": ["critic"]}
        critic = {"hidden_dims": list(self.critic_hidden), "activation": "elu", "obs_normalization": True}
        if self.algorithm == "sac":
            return {
                **common,
                "algorithm": {
                    "class_name": SAC_CLASS,
                    "learner_threads": self.learner_threads,
                    "num_updates": self.sac_updates,
                    "batch_size": self.sac_batch,
                    "num_warmup_transitions": self.sac_warmup,
                    "replay_buffer_capacity": self.sac_buffer,
                    "init_alpha": self.sac_alpha,
                    "target_entropy_std": self.sac_entropy_std,
                    "gamma": self.gamma,
                    "actor_learning_rate": (
                        self.learning_rate
                        if self.sac_actor_learning_rate is None
                        else self.sac_actor_learning_rate
                    ),
                    "critic_learning_rate": self.learning_rate,
                    "alpha_learning_rate": self.learning_rate,
                    "max_grad_norm": self.max_grad_norm,
                    "use_mixed_precision": self.mixed_precision,
                },
                "actor": rsl_actor_cfg(self.actor, max_speed),
                "critic": {"class_name": "QMLPModel", **critic},
            }
        return {
            **common,
            "algorithm": {
                "class_name": PPO_CLASS,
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
            "actor": rsl_actor_cfg(self.actor, max_speed),
            "critic": {"class_name": "MLPModel", **critic},
        }


_TEACHER: dict[str, Any] = {
    "num_envs": 96,
    "iterations": 3000,
    "epochs": 5,
    "entropy_coef": 0.005,
    # The adaptive rate climbs to 3e-3 within 20 iterations and undoes the warm start (measured).
    "schedule": "fixed",
    "learning_rate": 3e-4,
    "actor": DEFAULT_TEACHER_CFG,
    # A collision must cost more than the time penalty of a whole episode and the timeout
    # (0.1 x 300 + 5 = 35): at -20, crashing early paid once the evader was too fast to catch,
    # and in stage 6 (to 2.0 m/s) the collision rate rose to 30-60 % (measured).
    "task": {"perception": False, "randomization": {"enabled": True}, "reward": {"collision": -40.0}},
    "bc_task": {"perception": True, "randomization": {"enabled": True}},
    "window": 300,
    "min_episodes": 300,
}
"""The privileged-state teacher on PPO: an entity-set MLP on global_state in worlds without LiDAR
or PSTO (4-5x cheaper to simulate), through the whole curriculum (2.0 m/s, teams 2 -> 3 -> 4)."""

_TEACHER_SAC: dict[str, Any] = {
    **_TEACHER,
    "algorithm": "sac",
    "actor": {**DEFAULT_TEACHER_CFG, "head": "gaussian"},
    # The warm start's clone acts from the first step; its critic is a Q ensemble that the clone's
    # demonstrations do not fit, so the actor waits while the critics learn from the replay.
    "critic_warmup": 60,
    "sac_updates": 32,
    # With rsl-rl's defaults (all rates 3e-4, temperature 0.01, target spread 0.15) the released
    # clone chased entropy, its critics not yet ranking actions, and fell from 64 % to 15 %
    # captures in 19 iterations; a slower actor and a colder, lower target kept it (measured).
    "sac_actor_learning_rate": 3e-5,
    "sac_alpha": 1e-3,
    "sac_entropy_std": 0.1,
}
"""The teacher's preset on rsl-rl's SAC: the same worlds, curriculum, rewards and warm start."""


_FINETUNE_CYCLE = (
    Stage(2, (1.6, 2.0), (3, 9), 1.4),
    Stage(2, (0.8, 1.6), (0, 9), 1.4),
    Stage(3, (1.6, 2.0), (0, 6), 1.4),
    Stage(4, (1.6, 2.0), (0, 6), 1.4),
)
_FINETUNE: dict[str, Any] = {
    "iterations": 2000,
    "critic_warmup": 40,
    "entropy_coef": 0.0,
    "schedule": "fixed",
    "learning_rate": 3e-5,
    # Every 100 episodes the next stage (advance_at is met by any success), so the one policy keeps
    # meeting 2, 3 and 4 pursuers instead of drifting towards the last team it saw.
    "stages": tuple(dataclasses.asdict(s) for s in _FINETUNE_CYCLE * 12),
    "advance_at": 0.01,
    "window": 100,
    "min_episodes": 100,
    # Flown as evaluated (full speed, the guard, the braking evader), rewarded for catching soon:
    # the safety term also charges the wall, along which the distilled student corners the evader.
    "task": {
        "full_speed": True,
        "randomization": {"enabled": True},
        "guard": {"enabled": True},
        "evader": {"brake": True},
        "reward": {"w_pursuit": 0.0, "w_coord": 0.0, "w_form": 0.0, "w_safety": 0.0},
    },
}
"""PPO from a distilled full-speed student (``--init PATH``), its critic warmed up first."""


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
    # Learns on a laptop CPU in hours (its curve: docs/results_log.md).
    "default": {},
    # The privileged-state teacher, on PPO or on SAC.
    "teacher": _TEACHER,
    "teacher_sac": _TEACHER_SAC,
    # The PSTO student distilled from a teacher (--teacher PATH) with DAgger in the full simulation
    # (LiDAR, link, PSTO, domain randomisation), through the same curriculum.
    "student": {
        "algorithm": "distillation",
        "iterations": 1000,
        "epochs": 2,
        "learning_rate": 5e-4,
        "bc_episodes": 0,
    },
    # PPO from a distilled student's weights (--init PATH); measured to lose captures on these cores
    # (docs/training_log.md).
    "finetune": _FINETUNE,
    # The paper's learned baselines, on the shipped policy's recipe (PPO end to end after the same
    # warm start, same curriculum and settings): only the actor's inputs and network differ.
    **{kind: {"actor": cfg} for kind, cfg in DEFAULT_BASELINE_CFGS.items()},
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

BEFORE_OPTION: dict[str, Any] = {
    "schedule": "adaptive",
    "clipped_value_loss": True,
    "algorithm": "ppo",
    "backend": "local",
    "bootstrap_time_limit": True,
    "replay": 0.0,
    "bc_stage_controllers": (),
}
"""How training behaved before each of these TrainConfig fields existed."""
TUPLE_FIELDS = ("critic_hidden", "stages", "bc_stage_controllers")
"""TrainConfig fields that are tuples (JSON, in config.json, checkpoints and --set, has lists)."""


def make_config(preset: str, **overrides: Any) -> TrainConfig:
    """The preset's configuration with ``overrides`` (None: keep the preset's value)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    values = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return TrainConfig(preset=preset, **values)


def parse_settings(items: Iterable[str], flag: str = "--set") -> dict[str, Any]:
    """``["key=value", ...]`` from ``--set`` as TrainConfig overrides (values parsed as JSON)."""
    fields = {f.name for f in dataclasses.fields(TrainConfig)} - {"preset"}
    values = parse_assignments(items, flag, fields)
    return {k: tuple(v) if k in TUPLE_FIELDS and isinstance(v, list) else v for k, v in values.items()}


def config_from_checkpoint(saved: dict[str, Any], **overrides: Any) -> TrainConfig:
    """The TrainConfig a checkpoint recorded (``train_config``), with ``overrides`` (None: keep)."""
    # Options added after a checkpoint was written take the value that checkpoint was trained with.
    values = {**BEFORE_OPTION, **saved}
    values.update({name: tuple(values[name]) for name in TUPLE_FIELDS})
    values.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig(**values)
