"""Cascaded flight controllers, vectorised over drones (pure numpy + numba, no MuJoCo).

The cascade is the one of a flight stack: planar velocity command (+ altitude hold, + yaw
mode) -> desired acceleration (PI velocity loop, PID altitude loop, drag feed-forward) ->
collective thrust and desired attitude (geometric controller of Lee, Leok & McClamroch,
CDC 2010) -> body-rate setpoint (P on the SO(3) attitude error) -> body torques (PI rate
loop with gyroscopic compensation) -> motor mixer with saturation priorities -> rotor
thrust commands. Integrators are clamped and frozen while the stage below saturates
(anti-windup).

It runs every physics substep. One numba kernel serves both the array API
(:meth:`CascadedController.compute`) and the simulator's fast path
(:meth:`CascadedController.step_mujoco_arrays`), which reads MuJoCo's ``qpos`` / ``qvel``
free-joint layout directly and writes ``ctrl`` in place.
"""

from __future__ import annotations

import numba
import numpy as np

from psto_mj.control.config import GRAVITY, YAW_MODES, AirframeParams, ControllerConfig, pack_params
from psto_mj.control.kernel import KernelState, cascade, flight_step
from psto_mj.geometry import heading_to_world

__all__ = [
    "GRAVITY",
    "YAW_MODES",
    "AirframeParams",
    "CascadedController",
    "ControllerConfig",
    "KernelState",
    "clip_speed",
    "flight_step",
]


class CascadedController:
    """The cascade for ``num_drones`` drones, with its integrator state and setpoints.

    Args:
        num_drones: number of airframes flown by this controller.
        dt: controller period (the physics timestep), s.
        airframe: nominal airframe model.
        config: gains and limits.
    """

    def __init__(
        self,
        num_drones: int,
        dt: float,
        airframe: AirframeParams | None = None,
        config: ControllerConfig | None = None,
    ) -> None:
        if num_drones < 1:
            raise ValueError(f"num_drones must be >= 1, got {num_drones}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.num_drones = num_drones
        self.dt = float(dt)
        self.airframe = airframe or AirframeParams()
        self.config = config or ControllerConfig()
        self._prm = pack_params(self.airframe, self.config)
        n = num_drones
        self.v_ref = np.zeros((n, 2))
        self.z_ref = np.ones(n)
        self.yaw_ref = np.zeros(n)
        self.int_v = np.zeros((n, 3))
        self.int_w = np.zeros((n, 3))
        self.saturated = np.zeros(n, dtype=np.bool_)
        self._pos, self._quat = np.zeros((n, 3)), np.zeros((n, 4))
        self._vel, self._omega = np.zeros((n, 3)), np.zeros((n, 3))
        self._thrust = np.zeros((n, 4))
        self.kernel_state: KernelState | None = None

    def reset(self, z_ref: np.ndarray | float, yaw_ref: np.ndarray | float = 0.0) -> None:
        """Clear integrators and set the altitude and yaw references."""
        self.int_v[:] = 0.0
        self.int_w[:] = 0.0
        self.v_ref[:] = 0.0
        self.z_ref[:] = z_ref
        self.yaw_ref[:] = yaw_ref

    def set_velocity(self, v_xy: np.ndarray, frame: str = "heading", drones: slice | None = None) -> None:
        """Set planar velocity commands (n, 2), m/s, for all drones or the ``drones`` slice.

        ``frame="heading"``: in each drone's heading frame (body x forward, y left, level; the
        yaw reference), which is what a body-frame velocity command means for a tilting
        airframe; ``frame="world"``: world x / y.
        """
        sel = drones if drones is not None else slice(None)
        yaw = self.yaw_ref[sel]
        v_xy = np.asarray(v_xy, dtype=np.float64).reshape(len(yaw), 2)
        if frame == "world":
            self.v_ref[sel] = v_xy
        elif frame == "heading":
            self.v_ref[sel] = heading_to_world(v_xy, yaw)
        else:
            raise ValueError(f"frame must be 'heading' or 'world', got {frame!r}")

    def compute(self, pos: np.ndarray, quat: np.ndarray, vel: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Rotor thrusts (N, 4) in N from world position, quaternion (w, x, y, z), world
        velocity and body angular velocity (each (N, .)); advances the integrators by ``dt``."""
        n = self.num_drones
        args = [np.ascontiguousarray(a, dtype=np.float64).reshape(n, -1) for a in (pos, quat, vel, omega)]
        thrust = np.empty((n, 4))
        cascade(*args, *self._setpoints_and_gains(), thrust, self.saturated)
        return thrust

    def _setpoints_and_gains(self) -> tuple:
        """The cascade's arguments between the states and the outputs (views, not copies)."""
        return (self.v_ref, self.z_ref, self.yaw_ref, self._prm, self.int_v, self.int_w, self.dt)

    def bind_mujoco_layout(self, qpos_adr: np.ndarray, qvel_adr: np.ndarray, ctrl_adr: np.ndarray) -> None:
        """Remember where each drone's free joint and first rotor sit in qpos / qvel / ctrl."""
        n = self.num_drones
        qadr, vadr, cadr = (np.asarray(a, dtype=np.int64).reshape(n) for a in (qpos_adr, qvel_adr, ctrl_adr))
        self.kernel_state = KernelState(
            qadr,
            vadr,
            cadr,
            *self._setpoints_and_gains(),
            self._pos,
            self._quat,
            self._vel,
            self._omega,
            self._thrust,
            self.saturated,
        )

    def step_mujoco_arrays(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Fast path: read the states from MuJoCo's flat arrays and write rotor thrusts into ``ctrl``."""
        if self.kernel_state is None:
            raise RuntimeError("call bind_mujoco_layout() before step_mujoco_arrays()")
        flight_step(qpos, qvel, ctrl, self.kernel_state)

    @property
    def hover_thrust(self) -> float:
        """Nominal per-rotor hover thrust, N."""
        return self.airframe.mass * GRAVITY / 4.0


def at_speed_limit(v: np.ndarray, max_speed: float, floor: float = 0.1) -> np.ndarray:
    """Planar commands (..., 2) lengthened (or shortened) to ``max_speed``, direction kept.

    Commands slower than ``floor`` x ``max_speed`` have no direction to speak of and are only
    clipped; non-finite ones become zero, as in :func:`clip_speed`.
    """
    v = clip_speed(v, max_speed)
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    moving = speed > floor * max_speed
    return np.where(moving, v * (max_speed / np.where(moving, speed, 1.0)), v)


@numba.njit(cache=True)
def _clip_speed(v, max_speed, out) -> None:
    for i in range(v.shape[0]):
        x = v[i, 0] if np.isfinite(v[i, 0]) else 0.0
        y = v[i, 1] if np.isfinite(v[i, 1]) else 0.0
        s = min(1.0, max_speed / max(np.sqrt(x * x + y * y), 1e-12))
        out[i, 0], out[i, 1] = x * s, y * s


def clip_speed(v: np.ndarray, max_speed: float) -> np.ndarray:
    """Scale planar velocity commands (..., 2) so that their norm is at most ``max_speed``.

    Non-finite commands become zero (a policy that outputs NaN hovers instead of diverging).
    """
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1:] != (2,):
        raise ValueError(f"clip_speed needs planar commands of shape (..., 2), got {v.shape}")
    out = np.empty(v.shape)
    # Compiled: the simulator calls this every control step (2 us instead of 25 us for numpy's
    # norm and three ufuncs; the same operations in the same order, so the same bits).
    _clip_speed(np.ascontiguousarray(v).reshape(-1, 2), float(max_speed), out.reshape(-1, 2))
    return out
