"""Per-episode domain randomisation of the simulated airframes (never of the controller's model).

The nominal values are read once from the compiled model; each episode writes a scaled copy
into ``body_mass``, ``body_inertia``, the rotors' ``dynprm`` (time constant) and ``gainprm``
(thrust coefficient), and the free joints' ``dof_damping`` (drag). No recompilation.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from psto_mj.tasks.config import RandomizationConfig


@dataclass
class AirframeState:
    """Airframe parameters of every drone, (D,) or (D, k) arrays."""

    mass: np.ndarray
    inertia: np.ndarray
    motor_tau: np.ndarray
    thrust_gain: np.ndarray
    damping: np.ndarray

    @classmethod
    def read(cls, model: mujoco.MjModel, layout: dict[str, np.ndarray]) -> AirframeState:
        """The values currently in ``model`` for the drones of ``layout`` (see layout_indices)."""
        body, ctrl, dof = layout["body"], layout["ctrl"], layout["qvel"]
        acts = ctrl[:, None] + np.arange(4)
        dofs = dof[:, None] + np.arange(6)
        return cls(
            mass=model.body_mass[body].copy(),
            inertia=model.body_inertia[body].copy(),
            motor_tau=model.actuator_dynprm[acts, 0].copy(),
            thrust_gain=model.actuator_gainprm[acts, 0].copy(),
            damping=model.dof_damping[dofs].copy(),
        )

    def write(self, model: mujoco.MjModel, data: mujoco.MjData, layout: dict[str, np.ndarray]) -> None:
        """Store these values in ``model`` and refresh the constants that depend on them."""
        body, ctrl, dof = layout["body"], layout["ctrl"], layout["qvel"]
        acts = ctrl[:, None] + np.arange(4)
        dofs = dof[:, None] + np.arange(6)
        model.body_mass[body] = self.mass
        model.body_inertia[body] = self.inertia
        model.actuator_dynprm[acts, 0] = self.motor_tau
        model.actuator_gainprm[acts, 0] = self.thrust_gain
        model.dof_damping[dofs] = self.damping
        mujoco.mj_setConst(model, data)

    def randomized(self, cfg: RandomizationConfig, rng: np.random.Generator) -> AirframeState:
        """A randomised copy (one draw per drone; the four rotors of a drone share it)."""
        if not cfg.enabled:
            return self
        d = len(self.mass)
        u = lambda lo_hi, shape=(d,): rng.uniform(lo_hi[0], lo_hi[1], shape)  # noqa: E731
        tau = u(cfg.motor_tau)
        return AirframeState(
            mass=self.mass * u(cfg.mass_scale),
            inertia=self.inertia * u(cfg.inertia_scale)[:, None],
            motor_tau=np.repeat(tau[:, None], 4, axis=1),
            thrust_gain=self.thrust_gain * u(cfg.thrust_scale)[:, None],
            damping=self.damping * u(cfg.drag_scale)[:, None],
        )
