"""A PSTO policy averaged with its left-right reflection (``--controller psto+sym``).

Every observation is also fed to the actor reflected (:mod:`psto_mj.perception.reflection`: world
y -> -y, which maps each episode to another just as likely), and the reflected command, reflected
back, is averaged with the plain one. The result is exactly left-right symmetric: in the
reflection of a world it flies the reflection of what it flies here, which the plain actor does
only as far as training made it. One batch of twice the rows: the cost is the actor's, not the
simulator's.
"""

from __future__ import annotations

import numpy as np

from psto_mj.perception.reflection import reflect_commands, reflect_proprio, reflect_psto
from psto_mj.policies.base import Controller, PolicyWrapper
from psto_mj.policies.learned import SYMMETRIC_KEY, LearnedPolicy
from psto_mj.tasks.config import TaskConfig

__all__ = ["Reflected", "reflected"]


class Reflected(PolicyWrapper):
    """``inner``, a policy on the PSTO and proprioception, averaged with its reflection."""

    def __init__(self, inner: LearnedPolicy) -> None:
        inner.check_reflectable()
        self.inner = inner
        self.name = f"{inner.name}+sym"
        self.task_overrides = inner.task_overrides

    lead = property(lambda self: self.inner)

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        self.inner.reset(config)

    def act_arrays(self, psto: np.ndarray, proprio: np.ndarray, **_: object) -> np.ndarray:
        """The actor's outputs (N, 2) for PSTO (N, 2, rows, cols) and proprioception (N, 12),
        averaged with those of the reflected observations; before the speed limit."""
        psto, proprio = np.asarray(psto), np.asarray(proprio)
        n = len(psto)
        both = self.inner.act_groups(
            {
                "psto": np.concatenate([psto, reflect_psto(psto, self.inner.psto)]),
                "proprio": np.concatenate([proprio, reflect_proprio(proprio)]),
            }
        )
        return 0.5 * (both[:n] + reflect_commands(both[n:]))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.command(self.act_arrays(obs["psto"], obs["proprio"]))  # as the plain policy


def reflected(policy: LearnedPolicy) -> Controller:
    """``policy`` averaged with its reflection: :class:`Reflected`, or the policy itself where it
    is a symmetric ONNX export already (``export_onnx(..., symmetric=True)``), which the average
    would leave as it is at twice the cost."""
    return policy if policy.meta.get(SYMMETRIC_KEY) else Reflected(policy)
