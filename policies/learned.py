"""Trained policies as controllers: load a checkpoint (.pt) or an ONNX export (.onnx).

Two kinds of actor share this loader: the PSTO actor (``kind`` "psto", the default: the
dual-stream CNN on ``psto`` + ``proprio``) and the privileged-state teacher (``kind``
"teacher": :class:`~psto_mj.policies.teacher.EntitySetNetwork` on ``global_state``).

A checkpoint written by ``python -m psto_mj.train`` holds the actor's weights and
architecture, the PSTO encoder configuration it was trained with and the training task
configuration (:mod:`psto_mj.policies.policy_files`); an ONNX export carries the same information
in its metadata (:mod:`psto_mj.policies.onnx_graphs`). Both act with the Beta distribution's mean
(deterministic), mapped to body-frame velocities in m/s. The architectures a checkpoint's
``actor_cfg`` builds are :mod:`psto_mj.policies.architectures`'.
"""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from psto_mj.control.controllers import at_speed_limit, clip_speed
from psto_mj.perception.psto import PSTOConfig
from psto_mj.perception.reflection import plain_rows, reflect_commands, reflect_proprio, reflect_psto
from psto_mj.policies.architectures import (
    DEFAULT_ACTOR_CFG,
    DEFAULT_BASELINE_CFGS,
    DEFAULT_TEACHER_CFG,
    actor_kind,
    actor_obs_groups,
    build_actor,
)
from psto_mj.policies.base import GROUP_KEYS, Controller, check_runtime
from psto_mj.policies.compat import LibraryMismatchError, PolicyLoadError
from psto_mj.policies.onnx_graphs import export_model, file_sha256, onnx_info, session
from psto_mj.policies.policy_files import (
    ACTOR_KEYS,
    CHECKPOINT_FORMAT,
    FULL_SPEED_KEY,
    PROVENANCE,
    SYMMETRIC_KEY,
    demonstrator_provenance,
    flight_overrides,
    read_checkpoint,
    save_checkpoint,
    shipped_policy_path,
)

REFLECTABLE_GROUPS = ("psto", "proprio")
"""The observation groups whose reflection is known; an actor reading others cannot be reflected."""


# The policy-file and architecture names users import from here as well (docs/public_api.md).
__all__ = [
    "CHECKPOINT_FORMAT",
    "DEFAULT_BASELINE_CFGS",
    "DEFAULT_TEACHER_CFG",
    "LearnedPolicy",
    "LibraryMismatchError",
    "PolicyLoadError",
    "build_actor",
    "read_checkpoint",
    "save_checkpoint",
    "shipped_policy_path",
]


class LearnedPolicy(Controller):
    """A trained actor as a :class:`Controller`.

    Args:
        path: a checkpoint (``.pt``) or ONNX file; ``None`` loads the policy shipped with the package.
        shipped: which shipped policy ``path=None`` loads (``psto`` or ``teacher``).
        runtime: what a checkpoint acts through: ``torch``, or ``onnx`` (ONNX Runtime, one thread:
            about 4x faster per call on a CPU; the checkpoint's ``.onnx`` sibling when it was exported
            from this very file, else an export made in memory, about 2 s). An ``.onnx`` file always
            runs on ONNX Runtime.
        full_speed: fly every command at the task's speed limit, in the direction the actor
            chooses (:func:`~psto_mj.control.controllers.at_speed_limit`), as its demonstrators
            fly. A cloned actor's mean command is slower than its labels where it is unsure of
            their direction (the mean of unit vectors is shorter than one). ``None``: as the
            policy file says (its ``full_speed`` entry, which :meth:`save` and
            :meth:`export_onnx` write; the shipped student's is set).
        symmetric: a PSTO actor averaged with its left-right reflection (world y -> -y, which
            maps each episode to another just as likely; :mod:`psto_mj.perception.reflection`):
            every observation is fed to the actor as it is and reflected, in one batch, and the
            reflected output, reflected back, is averaged with the plain one. The policy is then
            exactly left-right symmetric, which the plain network is only as far as training
            made it. ``None``: as the policy file says (its ``symmetric`` entry; the shipped
            student's is set).
    """

    name = "psto"

    def __init__(
        self,
        path: str | Path | None = None,
        shipped: str = "psto",
        runtime: str = "torch",
        full_speed: bool | None = None,
        symmetric: bool | None = None,
    ) -> None:
        check_runtime(runtime)
        self.path = Path(path) if path is not None else shipped_policy_path(shipped)
        if not self.path.is_file():
            preset = "default" if shipped == "psto" else shipped
            hint = (
                " (no trained policy ships with this build; train one with python -m psto_mj.train "
                f"--preset {preset})"
            )
            raise FileNotFoundError(
                f"policy file {self.path} does not exist" + (hint if path is None else "")
            )
        self._session = None
        self._symmetric = self._graph_symmetric = False
        self.last_distribution: np.ndarray | None = None
        if self.path.suffix.lower() == ".onnx":
            self.actor = None
            self._load_onnx(self.path)
        else:
            self._load_checkpoint()
        self.full_speed = bool(self.meta.get(FULL_SPEED_KEY, False)) if full_speed is None else full_speed
        self.symmetric = bool(self.meta.get(SYMMETRIC_KEY, False)) if symmetric is None else symmetric
        if self.actor is not None and runtime == "onnx":
            self._attach_onnx_runtime()

    @classmethod
    def untrained(
        cls,
        seed: int = 0,
        psto: PSTOConfig | None = None,
        max_speed: float = 0.8,
        actor_cfg: dict[str, Any] | None = None,
    ) -> LearnedPolicy:
        """An actor (``actor_cfg``, default the PSTO actor) with freshly initialised weights from
        ``seed`` (for pipelines that need a policy before one is trained); it warns, because its
        actions mean nothing."""
        warnings.warn(
            "using an untrained actor (fixed seed); its actions are not a trained policy", stacklevel=2
        )
        self = cls.__new__(cls)
        self.path, self._session, self.last_distribution = None, None, None
        self.full_speed = self._symmetric = self._graph_symmetric = False
        self.psto = psto or PSTOConfig()
        self.max_speed = max_speed
        self.actor_cfg = actor_cfg or DEFAULT_ACTOR_CFG
        self.meta = {}
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.actor = build_actor(self.actor_cfg, self.psto, max_speed).eval()
        return self

    def _load_checkpoint(self) -> None:
        data = read_checkpoint(self.path, ACTOR_KEYS, "policy file")
        self.psto = PSTOConfig(**data["psto"])
        self.max_speed = float(data["max_speed"])
        self.actor_cfg = data["actor_cfg"]
        self.meta = {k: data[k] for k in (*PROVENANCE, FULL_SPEED_KEY, SYMMETRIC_KEY) if k in data}
        if "demonstrator" not in self.meta and (demo := demonstrator_provenance(data.get("train_config"))):
            self.meta["demonstrator"] = demo
        self.task_overrides = flight_overrides(data.get("task"))
        actor = build_actor(self.actor_cfg, self.psto, self.max_speed)
        try:
            actor.load_state_dict(data["actor_state_dict"])
        except RuntimeError as err:  # missing, unexpected or differently shaped tensors
            raise PolicyLoadError(
                f"{self.path}: the weights do not fit the actor architecture {self.actor_cfg} "
                f"(a checkpoint from another architecture or version?): {str(err).splitlines()[0]}"
            ) from err
        self.actor = actor.eval()

    def _load_onnx(self, path: Path) -> None:
        import onnx

        try:
            model = onnx.load(str(path))
        except Exception as err:
            raise PolicyLoadError(f"{path} is not a readable ONNX file: {err}") from err
        info = onnx_info(model)
        if info is None:
            raise PolicyLoadError(f"{path} is an ONNX file but not a psto_mj policy export (no metadata)")
        self.psto = PSTOConfig(**info["psto"])
        self.max_speed = float(info["max_speed"])
        self.actor_cfg = info.get("actor_cfg", {})
        self.meta = info
        self.task_overrides = flight_overrides(info)
        self._session = session(model)
        self._graph_symmetric = bool(info.get(SYMMETRIC_KEY))

    def _attach_onnx_runtime(self) -> None:
        """Act through ONNX Runtime: the sibling ``.onnx`` exported from this checkpoint with this
        policy's reflection setting, else an export in memory (the torch actor stays, for saving
        and exporting)."""
        import onnx

        sibling = self.path.with_suffix(".onnx")
        if sibling.is_file():
            with contextlib.suppress(Exception):  # unreadable or foreign: export instead
                model = onnx.load(str(sibling))
                info = onnx_info(model) or {}
                if (
                    info.get("source_sha256") == file_sha256(self.path)
                    and bool(info.get(SYMMETRIC_KEY)) == self._symmetric
                ):
                    self._session, self._graph_symmetric = session(model), self._symmetric
                    return
        self._session = session(self._onnx_model(self._symmetric))
        self._graph_symmetric = self._symmetric

    @property
    def symmetric(self) -> bool:
        """Whether the actor is averaged with its left-right reflection (see the class docs)."""
        return self._symmetric

    @symmetric.setter
    def symmetric(self, value: bool) -> None:
        value = bool(value)
        if value:
            self.check_reflectable()
        elif self._graph_symmetric:  # the ONNX graph averages: the plain actor needs another one
            if self.actor is None:
                raise ValueError(
                    f"{self.path} is a symmetric ONNX export (its graph averages the actor with its "
                    "reflection); fly the checkpoint it came from, or export it without --sym"
                )
            self._session, self._graph_symmetric = session(self._onnx_model()), False
        self._symmetric = value

    def _onnx_model(self, symmetric: bool = False) -> Any:
        """This actor as an ONNX model (:func:`~psto_mj.policies.onnx_graphs.export_model`) with its
        configuration, provenance, flight settings and the checkpoint's SHA-256 in the metadata;
        ``symmetric``: the actor averaged with its reflection in the graph."""
        import dataclasses

        if symmetric:
            self.check_reflectable()
        info = {
            "psto": dataclasses.asdict(self.psto),
            "max_speed": self.max_speed,
            "actor_cfg": self.actor_cfg,
        }
        info.update({k: v for k, v in self.meta.items() if k in PROVENANCE and k != "task"})
        info[FULL_SPEED_KEY] = self.full_speed
        info[SYMMETRIC_KEY] = symmetric
        info.update(self.task_overrides)
        if self.path is not None:
            info["source_sha256"] = file_sha256(self.path)
        return export_model(self.actor.as_onnx().eval(), info, self.psto if symmetric else None)

    @property
    def kind(self) -> str:
        """``psto`` (acts on the PSTO and proprioception), ``teacher`` (on ``global_state``), or a
        baseline of :data:`BASELINE_KINDS` (see :mod:`psto_mj.policies.baselines`)."""
        return actor_kind(self.actor_cfg)

    def check_reflectable(self) -> None:
        """Raise ValueError unless this actor reads the PSTO and proprioception alone, the groups
        whose left-right reflection is known (``+sym``, ``export_onnx(..., symmetric=True)``)."""
        if sorted(self.obs_groups) != sorted(REFLECTABLE_GROUPS):
            raise ValueError(
                f"a {self.kind} policy reads {', '.join(self.obs_groups)}; only a policy on "
                f"{' and '.join(REFLECTABLE_GROUPS)} alone (psto, a PSTO student) can be reflected"
            )

    @property
    def obs_groups(self) -> list[str]:
        """The observation groups this actor reads (:data:`GROUP_KEYS` names their task keys)."""
        return actor_obs_groups(self.actor_cfg)

    def act_groups(self, groups: dict[str, np.ndarray]) -> np.ndarray:
        """Velocity commands (N, 2) from the actor's observation groups by name (``psto``,
        ``proprio``, ``critic`` = global_state, ``intent``); extra groups are ignored."""
        from psto_mj.tasks.kernels import GLOBAL_STATE_DIM
        from psto_mj.tasks.perception import intent_dim

        widths = {
            "psto": (2, self.psto.rows, self.psto.cols),
            "proprio": (12,),
            "critic": (GLOBAL_STATE_DIM,),
            "intent": (intent_dim(self.psto),),
        }
        arrays: dict[str, np.ndarray] = {}
        for group in self.obs_groups:
            name = GROUP_KEYS[group]
            if groups.get(group) is None:
                raise ValueError(
                    f"a {self.kind} policy needs {name} (N, {', '.join(map(str, widths[group]))})"
                )
            x = np.ascontiguousarray(groups[group], dtype=np.float32)
            n = next(iter(arrays.values())).shape[0] if arrays else x.shape[0]
            if x.shape != (n, *widths[group]):
                want = ", ".join(map(str, (n if arrays else "N", *widths[group])))
                raise ValueError(f"a {self.kind} policy expects {name} ({want}), got {x.shape}")
            arrays[group] = x
        if not self._symmetric or self._graph_symmetric:
            return self._forward(arrays)
        # The reflection average: each row and its reflection in one batch of 2N rows.
        n = len(arrays["psto"])
        both = self._forward(
            {
                "psto": np.concatenate([arrays["psto"], reflect_psto(arrays["psto"], self.psto)]),
                "proprio": np.concatenate([arrays["proprio"], reflect_proprio(arrays["proprio"])]),
            }
        )
        if self.last_distribution is not None:
            self.last_distribution = plain_rows(self.last_distribution)  # as a graph's
        return 0.5 * (both[:n] + reflect_commands(both[n:]))

    def _forward(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        """The actor's outputs for validated groups (float32 arrays by group name)."""
        # rsl-rl's models take the 1-D groups concatenated in order as "obs", a CNN group by name.
        feeds = {"obs": np.ascontiguousarray(np.hstack([v for g, v in arrays.items() if g != "psto"]))}
        if "psto" in arrays:
            feeds["psto"] = arrays["psto"]
        if self._session is not None:
            return self._run_session(feeds)
        with torch.inference_mode():
            return self._plain(*(torch.from_numpy(v) for v in feeds.values())).numpy().astype(np.float64)

    def act_arrays(
        self,
        psto: np.ndarray,
        proprio: np.ndarray,
        global_state: np.ndarray | None = None,
        intent: np.ndarray | None = None,
    ) -> np.ndarray:
        """Velocity commands (N, 2) for PSTO (N, 2, rows, cols) and proprioception (N, 12), plus
        what a baseline also reads: ``global_state`` (N, D), ``intent`` (N, D')."""
        if "psto" not in self.obs_groups:
            raise ValueError(f"{self.path}: a {self.kind} policy acts on global_state; use act_state()")
        return self.act_groups({"psto": psto, "proprio": proprio, "critic": global_state, "intent": intent})

    def _run_session(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        out = self._session.run(None, feeds)
        self.last_distribution = out[1] if len(out) > 1 else None
        return out[0].astype(np.float64)

    def act_state(self, global_state: np.ndarray, intent: np.ndarray | None = None) -> np.ndarray:
        """Velocity commands (N, 2) of a policy on privileged state: the teacher on its
        ``global_state`` rows (N, D), OPEN on those and the ``intent`` vector."""
        if "psto" in self.obs_groups:
            raise ValueError(f"{self.path}: a {self.kind} policy acts on the PSTO grid; use act_arrays()")
        return self.act_groups({"critic": global_state, "intent": intent})

    @property
    def _plain(self) -> torch.nn.Module:
        """The actor on plain tensors, without TensorDict overhead per call."""
        if getattr(self, "_plain_module", None) is None:
            self._plain_module = self.actor.as_onnx().eval()
        return self._plain_module

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.command(self.act_groups({g: obs.get(GROUP_KEYS[g]) for g in self.obs_groups}))

    def command(self, action: np.ndarray) -> np.ndarray:
        """The env action for the actor's output ``action`` (N, 2): at the task's speed limit with
        :attr:`full_speed`, else as it is (the task clips it to its speed limit)."""
        if not self.full_speed:
            return action
        config = getattr(self, "config", None)  # reset() gives the task's limit; else the actor's
        return self.flown(action, config.pursuer_max_speed if config else self.max_speed)

    def flown(self, action: np.ndarray, max_speed: float) -> np.ndarray:
        """The commands the drones fly for the actor's output ``action`` (..., 2): at the speed
        limit in its direction with :attr:`full_speed`, else clipped to it."""
        return (at_speed_limit if self.full_speed else clip_speed)(action, max_speed)

    def save(self, path: str | Path) -> Path:
        """Write the actor alone (weights, architecture, encoder configuration, provenance): the
        small file that ships as ``psto_mj/data/psto_policy.pt``."""
        import dataclasses

        if self.actor is None:
            raise ValueError("this policy was loaded from ONNX; save the checkpoint it came from")
        payload = {
            "format": CHECKPOINT_FORMAT,
            "actor_cfg": self.actor_cfg,
            "actor_state_dict": self.actor.state_dict(),
            "psto": dataclasses.asdict(self.psto),
            "max_speed": self.max_speed,
            **self.meta,
            FULL_SPEED_KEY: self.full_speed,
            SYMMETRIC_KEY: self._symmetric,
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(path, payload)
        return path

    def export_onnx(self, path: str | Path, symmetric: bool | None = None) -> Path:
        """Write this actor as ONNX (PSTO actor: inputs ``obs`` = proprio (N, 12) and ``psto``;
        teacher: ``obs`` = global_state; outputs ``actions`` and, for a Beta head, ``distribution``)
        with its configuration, and the SHA-256 of the checkpoint it came from, in the metadata.

        ``symmetric`` (a PSTO actor only; ``None``: as :attr:`symmetric`): the graph flies what
        ``PATH+sym`` flies, the actor's output averaged with that of the reflected observation,
        reflected back; ``distribution`` is then the plain observation's."""
        import onnx

        if self.actor is None:
            raise ValueError("this policy was loaded from ONNX already")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.onnx")
        onnx.save(self._onnx_model(self._symmetric if symmetric is None else symmetric), str(tmp))
        tmp.replace(path)
        return path


def main(argv: list[str] | None = None) -> int:
    """``python -m psto_mj.policies.learned CHECKPOINT OUT.pt|OUT.onnx``: slim or export a policy."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m psto_mj.policies.learned",
        description="Write the actor of a training checkpoint as a small .pt policy or an .onnx export.",
    )
    parser.add_argument(
        "checkpoint", help="a checkpoint written by python -m psto_mj.train (or a slim policy)"
    )
    parser.add_argument("out", help="OUT.pt (actor only) or OUT.onnx")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument(
        "--full-speed",
        action="store_true",
        help="the written policy flies every command at the speed limit, in the direction it chooses",
    )
    speed.add_argument(
        "--mean-speed", action="store_true", help="the written policy flies the actor's mean command as it is"
    )
    reflection = parser.add_mutually_exclusive_group()
    reflection.add_argument(
        "--sym",
        action="store_true",
        help="the written PSTO policy is averaged with its left-right reflection (what PATH+sym "
        "flies; in an .onnx file, in its graph: one ONNX Runtime call)",
    )
    reflection.add_argument(
        "--plain", action="store_true", help="the written policy is the network alone (what PATH+plain flies)"
    )
    args = parser.parse_args(argv)
    full_speed = True if args.full_speed else False if args.mean_speed else None
    try:
        policy = LearnedPolicy(args.checkpoint, full_speed=full_speed)
    except (FileNotFoundError, PolicyLoadError) as err:
        parser.error(str(err))
    try:
        if args.sym or args.plain:
            policy.symmetric = args.sym
        out = policy.export_onnx(args.out) if args.out.lower().endswith(".onnx") else policy.save(args.out)
    except ValueError as err:
        parser.error(str(err))
    print(f"{out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
