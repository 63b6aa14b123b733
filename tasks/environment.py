"""The composer Environment of the pursuit task, with a leaner observation updater.

composer's ``observation.Updater`` schedules every observable through deques and ring buffers
so that it can support update intervals, delays, buffers and aggregators; for this task's nine
observables that bookkeeping cost more than the physics of a control step (measured:
~120 us of ~300). Every observable here is read exactly once per control step, so
:class:`EveryStepUpdater` reads them directly, and falls back to composer's machinery as soon
as an observable asks for anything else.
"""

from __future__ import annotations

import numpy as np
from dm_control import composer
from dm_control.composer import observation


def _is_plain(observable) -> bool:
    return (
        observable.update_interval in (None, 1)
        and observable.delay in (None, 0)
        and observable.buffer_size in (None, 1)
        and observable.aggregator is None
    )


class EveryStepUpdater(observation.Updater):
    """composer's Updater, reading each observable once per control step when all are plain."""

    def reset(self, physics, random_state) -> None:
        super().reset(physics, random_state)
        enabled = self._enabled_structure
        self._direct = not self._is_nested and all(_is_plain(e.observable) for e in enabled.values())
        if self._direct:
            self._latest = {name: np.asarray(e.observation_callable()) for name, e in enabled.items()}

    def prepare_for_next_control_step(self) -> None:
        if not self._direct:
            super().prepare_for_next_control_step()

    def update(self) -> None:
        if not self._direct:
            super().update()
            return
        self._step_counter += 1
        self._latest = {
            name: np.asarray(e.observation_callable()) for name, e in self._enabled_structure.items()
        }

    def get_observation(self):
        return dict(self._latest) if self._direct else super().get_observation()


class PursuitEnvironment(composer.Environment):
    """A ``composer.Environment`` whose observation updater is :class:`EveryStepUpdater`."""

    def _make_observation_updater(self):
        return EveryStepUpdater(
            self._task.observables,
            self._task.physics_steps_per_control_step,
            self._strip_singleton_obs_buffer_dim,
            self._delayed_observation_padding == composer.ObservationPadding.INITIAL_VALUE,
        )
