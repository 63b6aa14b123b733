"""Names in ``quadrotor.xml`` and the airframe numbers read back from its compiled model.

One place for both: code finds the model's elements by these names, and the controller's
nominal airframe (:class:`psto_mj.control.controllers.AirframeParams`), the LiDAR mounting and
the motor lag come from the compiled ``MjModel`` rather than being written out again.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources

import numpy as np

ROOT_BODY = "quadrotor"
FREE_JOINT = "root"
LIDAR_SITE = "lidar"
TOUCH_SENSOR = "touch"
"""The touch sensor whose site encloses the collision geoms: any contact on the airframe."""
CHASE_CAMERA = "chase"
LIVERY_MATERIAL = "livery"
ROTOR_ACTUATORS = ("thrust_fl", "thrust_fr", "thrust_rl", "thrust_rr")
"""In the mixer's order: front-left, front-right, rear-left, rear-right (each at its site)."""
COLLISION_GEOMS = ("hull", "rotor_fl", "rotor_fr", "rotor_rl", "rotor_rr")

LINEAR_DRAG = 0.25
"""Nominal translational drag, N s/m. MJCF's ``<freejoint>`` takes no damping, so the task
writes this into ``dof_damping`` after compiling (the XML cannot carry it)."""
ANGULAR_DRAG = 0.005
"""Nominal rotational drag, N m s/rad (as :data:`LINEAR_DRAG`)."""


def model_path() -> str:
    """Path of the packaged ``quadrotor.xml`` (works for editable and wheel installs)."""
    return str(resources.files("psto_mj.models") / "quadrotor.xml")


@dataclass(frozen=True)
class Airframe:
    """Nominal airframe numbers of the compiled model (SI units, body frame)."""

    mass: float
    inertia: tuple[float, float, float]
    arm_x: float
    arm_y: float
    yaw_coeff: float
    max_rotor_thrust: float
    motor_tau: float
    lidar_offset: tuple[float, float, float]
    footprint_radius: float
    """Planar radius of the collision geoms around the body's centre (what touches a wall), m."""


@functools.cache
def airframe() -> Airframe:
    """Read :class:`Airframe` from ``quadrotor.xml`` once per process."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(model_path())
    body = model.body(ROOT_BODY).id
    rotors = [model.actuator(name) for name in ROTOR_ACTUATORS]
    sites = np.array([model.site_pos[r.trnid[0]] for r in rotors])
    return Airframe(
        mass=float(model.body_subtreemass[body]),
        inertia=tuple(float(v) for v in model.body_inertia[body]),
        arm_x=float(np.abs(sites[:, 0]).max()),
        arm_y=float(np.abs(sites[:, 1]).max()),
        yaw_coeff=float(np.abs([r.gear[5] for r in rotors]).max()),
        max_rotor_thrust=float(max(r.ctrlrange[1] for r in rotors)),
        motor_tau=float(rotors[0].dynprm[0]),
        lidar_offset=tuple(float(v) for v in model.site(LIDAR_SITE).pos),
        footprint_radius=max(_planar_reach(model, model.geom(name).id) for name in COLLISION_GEOMS),
    )


def _planar_reach(model, geom: int) -> float:
    """How far from the body's centre, in the horizontal plane, geom ``geom`` reaches (m):
    exact for level cylinders, capsules, spheres and boxes, the bounding sphere otherwise."""
    import mujoco

    size, kind = model.geom_size[geom], model.geom_type[geom]
    t = mujoco.mjtGeom
    if kind in (t.mjGEOM_CYLINDER, t.mjGEOM_CAPSULE, t.mjGEOM_SPHERE):
        extent = float(size[0])
    elif kind == t.mjGEOM_BOX:
        extent = float(np.hypot(size[0], size[1]))
    else:
        extent = float(model.geom_rbound[geom])
    return float(np.hypot(*model.geom_pos[geom][:2])) + extent
