"""rsl-rl's algorithms with the thread policy of this 2-core machine: PPO, SAC and DAgger distillation.

Each is rsl-rl's own class driven through its public API (:class:`_LearnerThreads` wraps
``update``); PPO and SAC can hold the actor while the critic warms up (``freeze_actor``), and PPO
can anchor the actor to the weights it started from (:meth:`PursuitPPO.anchor_actor`).
"""

from __future__ import annotations

import time
from typing import Any

import torch
from rsl_rl.algorithms import PPO, SAC, Distillation


class _LearnerThreads:
    """The thread policy of a shared 2-core machine, for rsl-rl algorithms (a mixin).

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


class PursuitPPO(_LearnerThreads, PPO):
    """rsl-rl's PPO with the thread policy of :class:`_LearnerThreads`; while ``freeze_actor``
    is set, an update trains the critic alone (the actor's parameters get no gradient, so the
    optimiser leaves them as they are)."""

    freeze_actor = False
    anchor_rate = 0.0

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        if not self.freeze_actor:
            return super().update()
        self.actor.requires_grad_(False)
        try:
            return super().update()
        finally:
            self.actor.requires_grad_(True)

    def anchor_actor(self, weights: dict[str, torch.Tensor], rate: float) -> None:
        """After every optimiser step, move each actor parameter ``rate`` of the way back to
        ``weights`` (the actor's state dict it started from).

        Decoupled from the loss like AdamW's weight decay, so PPO's objective and rsl-rl's loop
        stay as they are; the actor can drift from the distilled weights by about
        ``learning_rate / rate`` per parameter at most, however long the run.
        """
        pairs = []
        for name, param in self.actor.named_parameters():
            pairs.append((param, weights[name].detach().clone().to(param)))
        self.anchor_rate = float(rate)

        def pull(*_: Any) -> None:
            with torch.no_grad():
                for param, ref in pairs:
                    param.lerp_(ref, self.anchor_rate)

        self.optimizer.register_step_post_hook(pull)


class PursuitSAC(_LearnerThreads, SAC):
    """rsl-rl's SAC with the thread policy of :class:`_LearnerThreads`; while ``freeze_actor`` is
    set, an update trains the critics (and the temperature) alone.

    SAC's actor step switches the critics' gradients off and on itself, so the actor is held by
    its optimiser's learning rate instead: Adam's step at rate 0 leaves every weight exactly as it
    was.
    """

    freeze_actor = False

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        if not self.freeze_actor:
            return super().update()
        groups = self.actor_optimizer.param_groups
        rates = [group["lr"] for group in groups]
        for group in groups:
            group["lr"] = 0.0
        try:
            return super().update()
        finally:
            for group, rate in zip(groups, rates):
                group["lr"] = rate


class PursuitDistillation(_LearnerThreads, Distillation):
    """rsl-rl's DAgger distillation with the thread policy of :class:`_LearnerThreads`, whose
    student acts on its mean action.

    The behaviour loss fits the mean of the student's Beta head and leaves its concentration
    free, so sampling from it (rsl-rl's default) adds noise that grows as training moves the
    concentration: starting from the shipped policy, the stochastic student's success rate fell
    from 1.0 to 0.59 in six iterations (measured). The evaluation acts on the mean too.
    """

    def act(self, obs: Any) -> torch.Tensor:
        self.student(obs, stochastic_output=True)  # sets the distribution rsl-rl's statistics read
        self.transition.actions = self.student.output_mean.detach()
        self.transition.privileged_actions = self.teacher(obs).detach()
        self.transition.observations = obs
        return self.transition.actions
