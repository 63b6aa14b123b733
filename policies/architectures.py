"""Actor architectures by configuration: what a policy file's ``actor_cfg`` builds, through rsl-rl.

An ``actor_cfg`` names its ``kind`` (the PSTO actor by default, the privileged-state teacher, or
one of the paper's learned baselines), its output ``head`` (Beta for PPO and distillation, a
squashed Gaussian for SAC) and the network's sizes; :func:`build_actor` turns it into the very
module training builds, so a checkpoint's weights load into it.
"""

from __future__ import annotations

import contextlib
import io
from typing import Any

import torch
from tensordict import TensorDict

from psto_mj.perception.psto import PSTOConfig
from psto_mj.policies.actor import actor_obs_example
from psto_mj.policies.compat import PolicyLoadError, library_mismatch

DEFAULT_ACTOR_CFG: dict[str, Any] = {
    "hidden_dims": [256, 128],
    "activation": "elu",
    "encoder": {"channels": [8, 16]},
}
DEFAULT_TEACHER_CFG: dict[str, Any] = {
    "kind": "teacher",
    "hidden_dims": [256, 128],
    "entity_dim": 64,
    "activation": "elu",
}
DEFAULT_BASELINE_CFGS: dict[str, dict[str, Any]] = {
    **{
        kind: {"kind": kind, "hidden_dims": [256, 128], "activation": "elu"}
        for kind in ("reactive", "velocity")
    },
    "separated": {
        "kind": "separated",
        "hidden_dims": [256, 128],
        "activation": "elu",
        "encoder": {"channels": [8, 16]},
    },
    "open": {"kind": "open", "hidden_dims": [256, 128], "entity_dim": 64, "heads": 4, "activation": "elu"},
}
"""The paper's learned baselines (:mod:`psto_mj.policies.baselines`): Purely Reactive,
Velocity-Aware, Separated-Input and OPEN."""
BASELINE_KINDS = tuple(DEFAULT_BASELINE_CFGS)
ACTOR_OBS_GROUPS: dict[str, list[str]] = {
    "psto": ["psto", "proprio"],
    "teacher": ["critic"],
    # The MLP baselines pick their few fields out of global_state themselves.
    "reactive": ["psto", "proprio", "critic"],
    "velocity": ["psto", "proprio", "critic"],
    "separated": ["psto", "proprio", "intent"],
    "open": ["critic", "intent"],
}
"""What each kind of actor reads, as training's observation groups."""
ACTOR_KINDS = tuple(ACTOR_OBS_GROUPS)


def beta_distribution_cfg(max_speed: float) -> dict[str, Any]:
    """rsl-rl distribution config: Beta samples in [0, 1]^2 scaled to [-v_max, v_max]^2 (the env
    then limits the norm to v_max)."""
    return {
        "class_name": "rsl_rl.modules.distribution:BetaDistribution",
        "action_range": (-max_speed, max_speed),
    }


def gaussian_distribution_cfg(max_speed: float) -> dict[str, Any]:
    """rsl-rl distribution config: a tanh-squashed Gaussian scaled to [-v_max, v_max]^2, the head
    rsl-rl's SAC requires (its log-probabilities are exact under the squashing)."""
    return {
        "class_name": "rsl_rl.modules.distribution:SquashedGaussianDistribution",
        "action_range": (-max_speed, max_speed),
    }


HEADS = {"beta": beta_distribution_cfg, "gaussian": gaussian_distribution_cfg}
"""An actor configuration's ``head`` (absent: ``beta``, every actor before SAC): its output distribution."""


def actor_head(actor_cfg: dict[str, Any]) -> str:
    """``beta`` (PPO and distillation) or ``gaussian`` (SAC) for ``actor_cfg``."""
    head = actor_cfg.get("head", "beta")
    if head not in HEADS:
        raise PolicyLoadError(f"unknown actor head {head!r}; known: {', '.join(HEADS)}")
    return head


def actor_kind(actor_cfg: dict[str, Any]) -> str:
    """``psto`` or ``teacher`` (checkpoints written before the teacher existed have no ``kind``)."""
    kind = actor_cfg.get("kind", "psto")
    if kind not in ACTOR_KINDS:
        raise PolicyLoadError(f"unknown actor kind {kind!r}; known: {', '.join(ACTOR_KINDS)}")
    return kind


def actor_obs_groups(actor_cfg: dict[str, Any]) -> list[str]:
    """The observation groups the actor reads (the training VecEnv's names)."""
    return list(ACTOR_OBS_GROUPS[actor_kind(actor_cfg)])


def rsl_actor_cfg(actor_cfg: dict[str, Any], max_speed: float) -> dict[str, Any]:
    """rsl-rl's model configuration (``class_name`` + keyword arguments) for ``actor_cfg``."""
    cfg = {k: v for k, v in actor_cfg.items() if k not in ("class_name", "kind", "head")}
    cfg.setdefault("distribution_cfg", HEADS[actor_head(actor_cfg)](max_speed))
    kind = actor_kind(actor_cfg)
    if kind == "psto":
        return {"class_name": "psto_mj.policies.actor:PSTOActor", **cfg}
    if kind in ("reactive", "velocity"):
        return {"class_name": "psto_mj.policies.baselines:BaselineActor", "kind": kind, **cfg}
    if kind == "separated":
        return {"class_name": "psto_mj.policies.baselines:SeparatedActor", **cfg}
    # State actors: rsl-rl's MLPModel with an entity network in place of its MLP.
    network_keys = ("hidden_dims", "entity_dim", "heads", "activation", "proximity")
    network = {k: cfg.pop(k) for k in network_keys if k in cfg}
    name = (
        "psto_mj.policies.baselines:AttentionNetwork"
        if kind == "open"
        else "psto_mj.policies.teacher:EntitySetNetwork"
    )
    return {"class_name": "MLPModel", "network_cfg": {"class_name": name, **network}, **cfg}


def build_actor(actor_cfg: dict[str, Any], psto: PSTOConfig, max_speed: float) -> torch.nn.Module:
    """The actor network exactly as training builds it (through rsl-rl) for these settings.

    Raises :class:`LibraryMismatchError` when rsl-rl cannot build even the default architecture
    (its API changed), :class:`PolicyLoadError` when only ``actor_cfg`` cannot be built.
    """
    try:
        return _build(actor_cfg, psto, max_speed)
    except (TypeError, ValueError, KeyError, AttributeError) as err:
        if actor_cfg != DEFAULT_ACTOR_CFG:
            try:
                _build(DEFAULT_ACTOR_CFG, PSTOConfig(), max_speed)
            except (TypeError, ValueError, KeyError, AttributeError):
                raise library_mismatch("rsl-rl-lib", err) from err
            raise PolicyLoadError(f"the actor architecture {actor_cfg} cannot be built: {err}") from err
        raise library_mismatch("rsl-rl-lib", err) from err


def observation_example(psto: PSTOConfig) -> TensorDict:
    """One row of zeros of every observation group a model may read (``psto``, ``proprio``,
    ``critic``, ``intent``), shaped as the task makes them with ``psto``."""
    from psto_mj.tasks.kernels import GLOBAL_STATE_DIM
    from psto_mj.tasks.perception import intent_dim

    obs = actor_obs_example(psto.rows, psto.cols)
    obs["critic"] = torch.zeros(1, GLOBAL_STATE_DIM)
    obs["intent"] = torch.zeros(1, intent_dim(psto))
    return obs


def _build(actor_cfg: dict[str, Any], psto: PSTOConfig, max_speed: float) -> torch.nn.Module:
    from rsl_rl.utils import resolve_class

    cls, cfg = resolve_class(rsl_actor_cfg(actor_cfg, max_speed))
    obs = observation_example(psto)
    with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints a note about shared encoders
        return cls(obs, {"actor": actor_obs_groups(actor_cfg)}, "actor", 2, **cfg)
