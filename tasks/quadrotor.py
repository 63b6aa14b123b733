"""The quadrotor as a composer entity, built from ``models/quadrotor.xml``."""

from __future__ import annotations

import numpy as np
from dm_control import composer, mjcf

from psto_mj.models.constants import (
    ANGULAR_DRAG,
    CHASE_CAMERA,
    COLLISION_GEOMS,
    FREE_JOINT,
    LIDAR_SITE,
    LINEAR_DRAG,
    LIVERY_MATERIAL,
    ROOT_BODY,
    ROTOR_ACTUATORS,
    model_path,
)
from psto_mj.palette import PURSUER_RGBA

__all__ = ["ANGULAR_DRAG", "LINEAR_DRAG", "Quadrotor", "layout_indices", "model_path"]

# Collision bits: obstacles and floor 1, boundary wall 2, drones 4. Pursuers collide with
# everything; the evader passes through the boundary (leaving the arena is its "escape").
PURSUER_CONAFFINITY = 1 | 2 | 4
EVADER_CONAFFINITY = 1 | 4


class Quadrotor(composer.Entity):
    """One airframe with four rotor actuators, IMU sensors and a ``lidar`` site.

    Args:
        name: model name, unique within the arena (e.g. ``pursuer_0``).
        role: ``pursuer`` or ``evader``; sets the collision mask and the livery.
        rgba: livery colour.
    """

    def _build(self, name: str, role: str = "pursuer", rgba: tuple[float, ...] = PURSUER_RGBA[0]) -> None:
        if role not in ("pursuer", "evader"):
            raise ValueError(f"role must be 'pursuer' or 'evader', got {role!r}")
        self._role = role
        self._mjcf_root = mjcf.from_path(model_path())
        self._mjcf_root.model = name
        # The arena adds the free joint to the attachment frame (MuJoCo only allows free
        # joints on top-level bodies), so the standalone model's own one goes.
        self._mjcf_root.find("joint", FREE_JOINT).remove()
        self._mjcf_root.find("material", LIVERY_MATERIAL).rgba = rgba
        conaffinity = PURSUER_CONAFFINITY if role == "pursuer" else EVADER_CONAFFINITY
        self._collision_geoms = [self._mjcf_root.find("geom", name) for name in COLLISION_GEOMS]
        for geom in self._collision_geoms:
            geom.conaffinity = conaffinity
        self._rotors = [self._mjcf_root.find("actuator", n) for n in ROTOR_ACTUATORS]
        self._root_body = self._mjcf_root.find("body", ROOT_BODY)

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def role(self) -> str:
        return self._role

    @property
    def rotors(self) -> list:
        """The four rotor actuators, in the mixer's order fl, fr, rl, rr."""
        return self._rotors

    @property
    def root_body(self):
        return self._root_body

    @property
    def collision_geoms(self) -> list:
        return self._collision_geoms

    @property
    def lidar_site(self):
        return self._mjcf_root.find("site", LIDAR_SITE)

    @property
    def chase_camera(self):
        return self._mjcf_root.find("camera", CHASE_CAMERA)

    def free_joint(self):
        """The free joint the arena attached this entity with."""
        return mjcf.get_frame_freejoint(self._mjcf_root)


def layout_indices(physics, drones: list[Quadrotor]) -> dict[str, np.ndarray]:
    """Addresses of each drone in MuJoCo's flat arrays, for the vectorised fast paths."""
    model = physics.model
    qadr, vadr, cadr, bodies, geoms = [], [], [], [], []
    for q in drones:
        jid = physics.bind(q.free_joint()).element_id
        qadr.append(model.jnt_qposadr[jid])
        vadr.append(model.jnt_dofadr[jid])
        cadr.append(physics.bind(q.rotors[0]).element_id)
        bodies.append(physics.bind(q.root_body).element_id)
        geoms.append([physics.bind(g).element_id for g in q.collision_geoms])
    for q, first in zip(drones, cadr):
        ids = [physics.bind(a).element_id for a in q.rotors]
        if ids != list(range(first, first + 4)):
            raise RuntimeError("rotor actuators of one drone must be contiguous in ctrl")
    return {
        "qpos": np.asarray(qadr, dtype=np.int64),
        "qvel": np.asarray(vadr, dtype=np.int64),
        "ctrl": np.asarray(cadr, dtype=np.int64),
        "body": np.asarray(bodies, dtype=np.int64),
        "geoms": np.asarray(geoms, dtype=np.int64),
    }
