"""The flight-controller loop of one control step: controllers and physics at 200 Hz, compiled.

Each physics substep runs the cascaded controllers (a numba kernel) and ``mj_step``. Called
from Python, that costs ~7 us of call overhead per substep (argument unboxing of the kernel,
the binding's ``mj_step`` wrapper), half an ``mj_step`` of this world; so the whole loop runs
inside one numba function that calls MuJoCo's C ``mj_step`` directly through
ctypes (the same shared library the Python bindings loaded), and records contacts from the
drones' touch sensors after every step.

If the library cannot be located (an unusual MuJoCo build), the same loop runs in Python.
Numba cannot cache functions that hold ctypes pointers, so the loop compiles once per
process (about a second; the controller kernel it calls is cached).
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numba
import numpy as np

from psto_mj.control.controllers import CascadedController, flight_step


def _load_mujoco_c():
    """MuJoCo's ``mj_step`` from the library the bindings use, or None."""
    here = os.path.dirname(mujoco.__file__)
    for path in sorted(
        glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))
    ):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        step = lib.mj_step
        step.argtypes, step.restype = [ctypes.c_void_p, ctypes.c_void_p], None
        return step
    return None


_C = _load_mujoco_c()

if _C is not None:
    _mj_step = _C

    @numba.njit
    def _loop(m_ptr, d_ptr, n_sub, qpos, qvel, ctrl, sensordata, touch_adr, touched, controller_state):
        for k in range(n_sub):
            flight_step(qpos, qvel, ctrl, controller_state)
            if k == n_sub - 1:
                break  # composer takes the last physics step with these rotor commands
            _mj_step(m_ptr, d_ptr)
            for i in range(touch_adr.shape[0]):
                if sensordata[touch_adr[i]] > 0.0:
                    touched[i] = True


class FlightLoop:
    """Runs ``n_sub - 1`` controlled physics steps and sets the rotor commands of the last one,
    which composer's ``physics.step()`` takes.

    Args:
        model, data: the MuJoCo world (composer's ``physics.model.ptr`` / ``physics.data.ptr``).
        controller: the cascade of every drone, bound to the world's layout.
        touch_adr: ``sensordata`` index of each drone's touch sensor.
        n_sub: physics steps per control step.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        controller: CascadedController,
        touch_adr: np.ndarray,
        n_sub: int,
    ) -> None:
        self.model, self.data, self.ctl, self.n_sub = model, data, controller, int(n_sub)
        self.touch_adr = np.asarray(touch_adr, dtype=np.int64)
        self.touched = np.zeros(len(self.touch_adr), dtype=np.bool_)
        self._views = (data.qpos, data.qvel, data.ctrl, data.sensordata)
        self.compiled = _C is not None

    def run(self) -> np.ndarray:
        """Advance; returns which drones touched anything during these steps (bool per drone)."""
        self.touched[:] = False
        qpos, qvel, ctrl, sensordata = self._views
        if self.compiled:
            _loop(
                self.model._address,
                self.data._address,
                self.n_sub,
                qpos,
                qvel,
                ctrl,
                sensordata,
                self.touch_adr,
                self.touched,
                self.ctl.kernel_state,
            )
            return self.touched
        for k in range(self.n_sub):
            self.ctl.step_mujoco_arrays(qpos, qvel, ctrl)
            if k == self.n_sub - 1:
                break
            mujoco.mj_step(self.model, self.data)
            self.touched |= sensordata[self.touch_adr] > 0
        return self.touched
