"""Training checkpoints: what a run saves, and reading one back to resume from it.

A training checkpoint is a policy checkpoint (:func:`psto_mj.policies.learned.read_checkpoint`
reads both) plus what resuming needs: the critic, the optimiser, the iteration, the curriculum's
state and the :class:`~psto_mj.training.config.TrainConfig` (``train_config``). The keys never
change meaning, so checkpoints of every earlier version resume.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
from pathlib import Path
from typing import Any

import torch

from psto_mj.policies.compat import PolicyLoadError
from psto_mj.policies.policy_files import ACTOR_KEYS, CHECKPOINT_FORMAT, read_checkpoint
from psto_mj.tasks.config import TaskConfig, config_to_dict
from psto_mj.training.config import BEFORE_OPTION, TrainConfig, config_from_checkpoint
from psto_mj.training.curriculum import Curriculum

TRAINING_KEYS = (*ACTOR_KEYS, "iteration", "curriculum", "train_config")
"""What resuming reads from every training checkpoint (all of them, in checkpoints of every version)."""
ALGORITHM_KEYS: dict[str, tuple[str, ...]] = {
    "ppo": ("optimizer_state_dict",),
    "distillation": ("optimizer_state_dict",),
    "sac": ("critic_state_dict", "target_critic_state_dict", "actor_optimizer_state_dict", "log_alpha"),
}
"""What each algorithm's checkpoints hold besides :data:`TRAINING_KEYS` (PPO's also hold
``critic_state_dict``, distillation's ``student_state_dict`` and ``teacher_state_dict``)."""


def load_checkpoint(path: str | Path) -> tuple[dict[str, Any], Path]:
    """A training checkpoint by file or run directory (its latest.pt), validated; and its path."""
    path = Path(path)
    if path.is_dir():
        path = path / "latest.pt"
    if not path.is_file():
        raise PolicyLoadError(f"checkpoint {path} does not exist")
    data = read_checkpoint(path, TRAINING_KEYS, "training checkpoint")
    algorithm = {**BEFORE_OPTION, **data["train_config"]}["algorithm"]
    missing = [k for k in ALGORITHM_KEYS.get(algorithm, ()) if k not in data]
    if missing:
        raise PolicyLoadError(
            f"{path} is not a psto_mj {algorithm} training checkpoint: it lacks {', '.join(missing)}"
        )
    return data, path


def resume_config(data: dict[str, Any], **overrides: Any) -> TrainConfig:
    """The configuration to continue ``data``'s run with (``overrides``: None keeps the saved value)."""
    saved = data["train_config"]
    cfg = config_from_checkpoint(saved, **overrides)
    if cfg.actor != saved["actor"]:
        raise PolicyLoadError("the checkpoint's actor architecture differs from the configuration")
    trained = saved.get("algorithm", BEFORE_OPTION["algorithm"])
    if cfg.algorithm != trained:
        raise PolicyLoadError(
            f"the checkpoint was trained with {trained}, not {cfg.algorithm}; resume it with its own "
            f"algorithm, or start a new run from its actor with --init"
        )
    return cfg


def load_into(alg: Any, data: dict[str, Any]) -> None:
    """Load a checkpoint's networks and optimiser into rsl-rl's ``alg`` (PPO or distillation).

    A distillation run resumes its student, teacher and optimiser from its own checkpoint; given
    any other policy file, rsl-rl's distillation loads that file's actor as the teacher.
    """
    own = "student_state_dict" in data
    load_cfg = {"student": True, "teacher": True, "optimizer": True, "iteration": True} if own else None
    try:
        alg.load(data, load_cfg, strict=True)
    except (RuntimeError, KeyError, ValueError) as err:
        raise PolicyLoadError(
            f"the checkpoint does not fit this configuration's networks (another architecture?): "
            f"{str(err).splitlines()[0]}"
        ) from err


def read_teacher(path: str | Path, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """The policy file a distillation run learns from (a training checkpoint or a slim policy);
    ``extra`` keys come along where the file has them."""
    path = Path(path)
    if not path.is_file():
        raise PolicyLoadError(f"teacher checkpoint {path} does not exist")
    data = read_checkpoint(path, ACTOR_KEYS, "policy file")
    # A distillation checkpoint's actor is its student; the teacher is what it learned from.
    kept = ("iteration", "samples", "wall_time", "max_speed", *extra)
    return {
        "actor_state_dict": data["actor_state_dict"],
        "actor_cfg": data["actor_cfg"],
        **{k: data[k] for k in kept if k in data},
    }


WIDENING_OPTIONS: dict[str, Any] = {"proximity": 0.0}
"""Actor options that only append inputs, with the value that means "none": an init actor
trained without one starts an actor with it, through :func:`widen_inputs`."""


def _narrow(actor_cfg: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in actor_cfg.items() if k not in WIDENING_OPTIONS}


def read_init_actor(path: str | Path, actor_cfg: dict[str, Any]) -> dict[str, Any]:
    """The policy file a new run's actor starts from, checked against the run's ``actor_cfg``.

    Its architecture must be the configuration's, or the configuration's less some of
    :data:`WIDENING_OPTIONS`. A PPO checkpoint's critic comes along (``critic_state_dict``).
    """
    data = read_teacher(path, extra=("critic_state_dict",))
    saved = data["actor_cfg"]
    saved_plain = all(saved.get(k, none) == none for k, none in WIDENING_OPTIONS.items())
    if saved != actor_cfg and not (saved_plain and _narrow(saved) == _narrow(actor_cfg)):
        raise PolicyLoadError(
            f"init actor {path}: its architecture ({saved.get('kind', 'psto')}) differs "
            "from the configuration's actor; start from a policy trained with the same actor settings"
        )
    return data


def widen_inputs(saved: dict[str, torch.Tensor], target: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``saved`` weights laid out for a network whose ``target`` state differs only by wider inputs.

    A 2-D weight with more columns in ``target`` keeps the saved columns first and gets zeros
    for the new ones, so the wider network computes what the saved one did until those weights
    learn (the new inputs come last, as :class:`~psto_mj.policies.teacher.EntitySetNetwork`
    appends them).
    """
    if set(saved) != set(target):
        raise PolicyLoadError(
            f"init actor: the weights do not fit (parameters {sorted(set(saved) ^ set(target))[:4]} differ)"
        )
    out = {}
    for key, want in target.items():
        have = saved[key]
        if have.shape == want.shape:
            out[key] = have
        elif have.dim() == 2 and have.shape[0] == want.shape[0] and have.shape[1] < want.shape[1]:
            wide = torch.zeros_like(want)
            wide[:, : have.shape[1]] = have
            out[key] = wide
        else:
            raise PolicyLoadError(
                f"init actor: the weights do not fit ({key}: {tuple(have.shape)} against {tuple(want.shape)})"
            )
    return out


def load_actor_weights(alg: Any, data: dict[str, Any]) -> bool:
    """Start ``alg``'s actor (PPO) or student (distillation) from :func:`read_init_actor`'s ``data``,
    widened where the configuration adds inputs; a PPO run also takes the file's critic where it
    fits (so PPO does not start from an untrained value). True when the critic was taken."""
    model = alg.student if hasattr(alg, "student") else alg.actor
    try:
        model.load_state_dict(widen_inputs(data["actor_state_dict"], model.state_dict()), strict=True)
    except RuntimeError as err:
        raise PolicyLoadError(f"init actor: the weights do not fit ({str(err).splitlines()[0]})") from err
    critic, saved = getattr(alg, "critic", None), data.get("critic_state_dict")
    if critic is None or saved is None:
        return False
    fits = set(saved) == set(critic.state_dict()) and all(
        saved[k].shape == v.shape for k, v in critic.state_dict().items()
    )
    if fits:
        critic.load_state_dict(saved, strict=True)
    return fits


def teacher_provenance(path: str | Path, teacher: dict[str, Any]) -> dict[str, Any]:
    """What a student records of its teacher: the file, its architecture and its training."""
    return {
        "path": str(path),
        "actor_cfg": teacher["actor_cfg"],
        **{k: teacher[k] for k in ("iteration", "samples", "wall_time") if k in teacher},
    }


def make_payload(
    alg_state: dict[str, Any],
    *,
    iteration: int,
    samples: int,
    wall_time: float,
    curriculum: Curriculum,
    cfg: TrainConfig,
    task: TaskConfig,
    teacher: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A checkpoint: rsl-rl's ``alg.save()`` state plus the run's bookkeeping.

    ``iteration`` counts the iterations completed (the next one to run); ``iter`` repeats it
    under rsl-rl's own name. A distillation checkpoint's ``actor_state_dict`` is its student (so
    it loads as a policy like any other), and ``teacher`` records where the teacher came from.
    """
    payload = dict(alg_state)
    if "student_state_dict" in payload:
        payload["actor_state_dict"] = payload["student_state_dict"]
    if teacher is not None:
        payload["teacher"] = teacher
    payload.update(
        format=CHECKPOINT_FORMAT,
        iter=iteration,
        iteration=iteration,
        samples=samples,
        wall_time=wall_time,
        stage=curriculum.stage,
        curriculum=curriculum.state_dict(),
        actor_cfg=cfg.actor,
        psto=dataclasses.asdict(task.psto),
        max_speed=task.pursuer_max_speed,
        task=config_to_dict(task),
        train_config=dataclasses.asdict(cfg),
        library={"rsl-rl-lib": _version("rsl-rl-lib"), "torch": torch.__version__},
    )
    return payload


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None
