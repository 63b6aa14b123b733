"""psto_mj: decentralized multi-quadrotor pursuit from raw LiDAR, in MuJoCo.

Data flow: ``models/quadrotor.xml`` -> entities and arena (:mod:`psto_mj.tasks`) -> the
composer pursuit task -> sensors (LiDAR, radio link) -> the PSTO encoder
(:mod:`psto_mj.perception.psto`) -> a policy (:mod:`psto_mj.policies`) -> cascaded flight
controllers (:mod:`psto_mj.control.controllers`) -> rotor actuators. Training
(:mod:`psto_mj.train`) and the log replay (:mod:`psto_mj.sim2real`) share that encoder.
"""

import os as _os

__version__ = "0.2.0"


def _default_gl_backend() -> None:
    """Headless first: without a display, render through OSMesa (or EGL if OSMesa is absent)."""
    if "MUJOCO_GL" in _os.environ or _os.environ.get("DISPLAY"):
        return
    from ctypes.util import find_library

    _os.environ["MUJOCO_GL"] = "osmesa" if find_library("OSMesa") else "egl"
    _os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])


_default_gl_backend()
