"""PSTO policies averaged (``--controller 'psto+sym&PATH+full+sym'``).

Each member reads the same observation and gives its actor's output before the speed limit; the
ensemble flies their mean as the members fly their own outputs (at the speed limit for a
full-speed policy). Averaging networks trained apart cancels part of what each learned by chance,
as the reflection average (``+sym``, :attr:`LearnedPolicy.symmetric
<psto_mj.policies.learned.LearnedPolicy.symmetric>`) does for one network; its main use
is as a labeller, to distil the average back into one network (``--set bc_controller=...``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from psto_mj.policies import ENSEMBLE_SEPARATOR
from psto_mj.policies.base import Controller, PolicyWrapper
from psto_mj.policies.learned import LearnedPolicy
from psto_mj.tasks.config import TaskConfig

__all__ = ["Averaged"]


class Averaged(PolicyWrapper):
    """The mean of the PSTO policies ``members`` (each with its own ``+full`` / ``+sym``)."""

    def __init__(self, members: Sequence[Controller]) -> None:
        members = list(members)
        if len(members) < 2:
            raise ValueError(
                f"an ensemble ({ENSEMBLE_SEPARATOR}) needs two or more policies, got {len(members)}"
            )
        first = members[0]
        for m in members:
            if not isinstance(m, LearnedPolicy) or "psto" not in m.obs_groups:
                raise ValueError(
                    f"{m.name}: an ensemble averages PSTO policies (psto, a .pt / .onnx file of one, "
                    "with +full or +sym), not this controller"
                )
            # The members read one observation and fly one way: they must agree on both.
            for what, mine, theirs in (
                ("PSTO grid", m.psto, first.psto),
                ("task overrides", m.task_overrides, first.task_overrides),
                ("speed (+full / +mean)", m.full_speed, first.full_speed),
            ):
                if mine != theirs:
                    raise ValueError(
                        f"{m.name} and {first.name} differ in their {what} ({mine} against {theirs}); "
                        "an ensemble's policies must fly in one task, one way"
                    )
        self.members = members
        self.name = ENSEMBLE_SEPARATOR.join(m.name for m in members)
        self.task_overrides = first.task_overrides

    lead = property(lambda self: self.members[0])

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        for m in self.members:
            m.reset(config)

    def act_arrays(self, psto: np.ndarray, proprio: np.ndarray, **_: object) -> np.ndarray:
        """The members' outputs (N, 2) before the speed limit, averaged."""
        return np.mean([m.act_arrays(psto, proprio) for m in self.members], axis=0)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.command(self.act_arrays(obs["psto"], obs["proprio"]))
