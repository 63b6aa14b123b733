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

from psto_mj.policies.learned import (
    ACTOR_KEYS,
    CHECKPOINT_FORMAT,
    PolicyLoadError,
    read_checkpoint,
)
from psto_mj.tasks.config import TaskConfig, config_to_dict
from psto_mj.training.config import TrainConfig, config_from_checkpoint
from psto_mj.training.curriculum import Curriculum

TRAINING_KEYS = (
    *ACTOR_KEYS,
    "critic_state_dict",
    "optimizer_state_dict",
    "iteration",
    "curriculum",
    "train_config",
)
"""What resuming reads from a checkpoint (all of them, in checkpoints of every version)."""


def load_checkpoint(path: str | Path) -> tuple[dict[str, Any], Path]:
    """A training checkpoint by file or run directory (its latest.pt), validated; and its path."""
    path = Path(path)
    if path.is_dir():
        path = path / "latest.pt"
    if not path.is_file():
        raise PolicyLoadError(f"checkpoint {path} does not exist")
    return read_checkpoint(path, TRAINING_KEYS, "training checkpoint"), path


def resume_config(data: dict[str, Any], **overrides: Any) -> TrainConfig:
    """The configuration to continue ``data``'s run with (``overrides``: None keeps the saved value)."""
    saved = data["train_config"]
    cfg = config_from_checkpoint(saved, **overrides)
    if cfg.actor != saved["actor"]:
        raise PolicyLoadError("the checkpoint's actor architecture differs from the configuration")
    return cfg


def load_into(alg: Any, data: dict[str, Any]) -> None:
    """Load the checkpoint's networks and optimiser into rsl-rl's PPO ``alg``."""
    try:
        alg.load(data, None, strict=True)
    except (RuntimeError, KeyError, ValueError) as err:
        raise PolicyLoadError(
            f"the checkpoint does not fit this configuration's networks (another architecture?): "
            f"{str(err).splitlines()[0]}"
        ) from err


def make_payload(
    alg_state: dict[str, Any],
    *,
    iteration: int,
    samples: int,
    wall_time: float,
    curriculum: Curriculum,
    cfg: TrainConfig,
    task: TaskConfig,
) -> dict[str, Any]:
    """A checkpoint: rsl-rl's ``alg.save()`` state plus the run's bookkeeping.

    ``iteration`` counts the PPO iterations completed (the next one to run); ``iter`` repeats it
    under rsl-rl's own name.
    """
    payload = dict(alg_state)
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
