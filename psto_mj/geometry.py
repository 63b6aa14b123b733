"""Rigid-body frame helpers shared by the simulator, the encoder side and the log replay.

Quaternions are (w, x, y, z), MuJoCo's convention. Every function broadcasts over leading
axes so that one call serves one agent or a whole batch of worlds.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _quat_to_mat(q, out) -> None:
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[i, 0, 0] = 1 - 2 * (y * y + z * z)
        out[i, 0, 1] = 2 * (x * y - w * z)
        out[i, 0, 2] = 2 * (x * z + w * y)
        out[i, 1, 0] = 2 * (x * y + w * z)
        out[i, 1, 1] = 1 - 2 * (x * x + z * z)
        out[i, 1, 2] = 2 * (y * z - w * x)
        out[i, 2, 0] = 2 * (x * z - w * y)
        out[i, 2, 1] = 2 * (y * z + w * x)
        out[i, 2, 2] = 1 - 2 * (x * x + y * y)


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in (w, x, y, z) order."""
    q = np.asarray(quat, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quat_to_mat needs quaternions of shape (..., 4), got {q.shape}")
    out = np.empty(q.shape[:-1] + (3, 3))
    # One compiled pass (about 1 us) instead of nine numpy expressions (about 20 us): the
    # simulator calls this several times per control step. The arithmetic is the same, in the
    # same order, so the matrices are bit for bit those of the numpy expressions.
    _quat_to_mat(np.ascontiguousarray(q).reshape(-1, 4), out.reshape(-1, 3, 3))
    return out


def yaw_quat(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternion (..., 4) of a pure rotation by ``yaw`` radians about world z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)


def yaw_from_quat(quat: np.ndarray) -> np.ndarray:
    """Heading (rad) of the body x axis projected on the world xy plane."""
    q = np.asarray(quat, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def heading_to_world(v: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Planar vectors (..., 2) in the heading frame of drones with yaw ``yaw`` (...), in world x / y."""
    v = np.asarray(v, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def world_to_body(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """The paper's eq. (5): ``R^T (p - p_i)`` for world points (..., K, 3).

    ``pos`` (..., 3) and ``quat`` (..., 4) are the body's world pose; leading axes broadcast.
    """
    rot = quat_to_mat(quat)
    rel = np.asarray(points, dtype=np.float64) - np.asarray(pos, dtype=np.float64)[..., None, :]
    return np.einsum("...ji,...kj->...ki", rot, rel)


def unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Vectors scaled to unit length along the last axis; zero vectors stay zero."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > eps, v / np.maximum(n, eps), 0.0)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of (..., 4) quaternions: rotating by ``b``, then by ``a``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def rpy_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (4,) of the ROS roll-pitch-yaw angles (rad): ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    axis = np.eye(3)
    qx = np.concatenate([[np.cos(roll / 2)], np.sin(roll / 2) * axis[0]])
    qy = np.concatenate([[np.cos(pitch / 2)], np.sin(pitch / 2) * axis[1]])
    return quat_mul(yaw_quat(yaw), quat_mul(qy, qx))
