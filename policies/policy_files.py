"""Policy files: the checkpoint format every trained policy is written in, and the shipped ones.

A checkpoint written by ``python -m psto_mj.train`` (or slimmed by ``python -m
psto_mj.policies.learned``) is a dict of :data:`CHECKPOINT_FORMAT` with at least
:data:`ACTOR_KEYS`; it may keep the run's provenance (:data:`PROVENANCE`) and the two flight
settings (:data:`FULL_SPEED_KEY`, :data:`SYMMETRIC_KEY`).
"""

from __future__ import annotations

from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from psto_mj.policies.compat import PolicyLoadError

CHECKPOINT_FORMAT = "psto_mj.checkpoint"
SHIPPED_POLICY = "psto_policy.pt"
PROVENANCE = ("iteration", "stage", "samples", "wall_time", "task", "teacher", "demonstrator")
"""What a policy file keeps of the run that made it (a slim file keeps it too): ``teacher`` is the
policy a student learned from (``training.checkpoints.teacher_provenance``), ``demonstrator`` the
warm start's (:func:`demonstrator_provenance`)."""
FULL_SPEED_KEY = "full_speed"
"""A policy file's flight setting: every command flown at the speed limit
(:class:`~psto_mj.policies.learned.LearnedPolicy`)."""
SYMMETRIC_KEY = "symmetric"
"""A policy file's second flight setting: the actor averaged with its left-right reflection
(:attr:`~psto_mj.policies.learned.LearnedPolicy.symmetric`; the shipped student's is set). In an
ONNX export's metadata it says the graph does the averaging itself (``export_onnx(...,
symmetric=True)``)."""
SHIPPED_POLICIES = {
    "psto": SHIPPED_POLICY,
    "teacher": "teacher_policy.pt",
    "reactive": "reactive_policy.pt",
    "velocity": "velocity_policy.pt",
    "separated": "separated_policy.pt",
    "open": "open_policy.pt",
}
"""Named policies that ship in ``psto_mj/data``: the PSTO policy, the privileged-state teacher and
the paper's learned baselines."""
ACTOR_KEYS = ("actor_cfg", "actor_state_dict", "psto", "max_speed")
"""What every checkpoint holds: enough to rebuild the actor
(:meth:`~psto_mj.policies.learned.LearnedPolicy.save` writes only these)."""


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write atomically: a crash mid-write never leaves a broken checkpoint behind."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def demonstrator_provenance(train: dict[str, Any] | None) -> dict[str, Any] | None:
    """What a training run's warm start cloned, from its recorded ``train_config``: the
    demonstrator (a heuristic spec or a policy file), its DAgger rounds and the actor they started
    from; None when the run cloned nothing (a distillation run, no episodes or demonstrator, or
    ``init_actor`` without rounds). ``TrainingRun`` asks the same question to decide whether the
    warm start runs, so the record and the run cannot disagree."""
    if not train or train.get("algorithm") == "distillation":
        return None  # a distillation run learns from its teacher instead
    if train.get("bc_episodes", 0) <= 0 or not train.get("bc_controller"):
        return None
    init = train.get("init_actor", "")
    if init and train.get("bc_dagger", 0) <= 0:
        return None  # an init actor replaces the warm start unless rounds start from it
    stage_controllers = list(train.get("bc_stage_controllers") or ())
    return {
        "controller": train["bc_controller"],
        "dagger_rounds": int(train.get("bc_dagger", 0)),
        **({"init_actor": init} if init else {}),
        # per stage, "" where bc_controller demonstrated
        **({"stage_controllers": stage_controllers} if stage_controllers else {}),
    }


def read_checkpoint(
    path: str | Path, required: Iterable[str] = ACTOR_KEYS, kind: str = "policy file"
) -> dict:
    """The payload of a checkpoint written by :func:`save_checkpoint`, validated.

    Raises :class:`PolicyLoadError` when ``path`` cannot be unpickled, is not of
    :data:`CHECKPOINT_FORMAT`, or lacks one of the ``required`` keys (``kind`` names what was
    expected in that message, e.g. "training checkpoint").
    """
    if not Path(path).is_file():
        found = "is a directory, not a file" if Path(path).is_dir() else "does not exist"
        raise PolicyLoadError(f"{path} {found}: give the path of a checkpoint (.pt)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises many types for a damaged file
        raise PolicyLoadError(f"{path} is not a readable checkpoint (corrupt or truncated?): {err}") from err
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise PolicyLoadError(
            f"{path} is not a psto_mj checkpoint (no format={CHECKPOINT_FORMAT!r}); "
            "pass a file written by python -m psto_mj.train or its ONNX export"
        )
    missing = [k for k in required if k not in data]
    if missing:
        raise PolicyLoadError(f"{path} is not a psto_mj {kind}: it lacks {', '.join(missing)}")
    return data


def shipped_policy_path(name: str = "psto") -> Path:
    """Where a policy that ships with the package lives (``name``: a key of SHIPPED_POLICIES)."""
    return Path(str(resources.files("psto_mj") / "data" / SHIPPED_POLICIES[name]))


def flight_overrides(task: dict[str, Any] | None) -> dict[str, Any]:
    """The TaskConfig overrides a policy flies with, from its training task (or its ONNX
    metadata): the collision guard, when it trained behind one (its commands assume it)."""
    guard = (task or {}).get("guard")
    return {"guard": dict(guard)} if isinstance(guard, dict) and guard.get("enabled") else {}
