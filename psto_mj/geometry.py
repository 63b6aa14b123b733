"""Rigid-body frame helpers shared by the simulator, the encoder side and the log replay.

Quaternions are (w, x, y, z), MuJoCo's convention. Every function broadcasts over leading
axes so that one call serves one agent or a whole batch of worlds.
"""

from __future__ import annotations

import numpy as np


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in (w, x, y, z) order."""
    q = np.asarray(quat, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), w >= 0, from rotation matrices (..., 3, 3)."""
    m = np.asarray(mat, dtype=np.float64)
    r00, r01, r02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    r10, r11, r12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    r20, r21, r22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # Shepperd's method: each row is proportional to q, scaled by one of its components;
    # the row with the largest diagonal term is the best conditioned.
    rows = np.stack(
        [
            np.stack([1 + r00 + r11 + r22, r21 - r12, r02 - r20, r10 - r01], -1),
            np.stack([r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20], -1),
            np.stack([r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21], -1),
            np.stack([r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22], -1),
        ],
        axis=-2,
    )
    diag = np.stack([rows[..., i, i] for i in range(4)], -1)
    k = np.argmax(diag, axis=-1)
    q = np.take_along_axis(rows, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def yaw_quat(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternion (..., 4) of a pure rotation by ``yaw`` radians about world z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)


def yaw_from_quat(quat: np.ndarray) -> np.ndarray:
    """Heading (rad) of the body x axis projected on the world xy plane."""
    q = np.asarray(quat, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def world_to_body(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """The paper's eq. (5): ``R^T (p - p_i)`` for world points (..., K, 3).

    ``pos`` (..., 3) and ``quat`` (..., 4) are the body's world pose; leading axes broadcast.
    """
    rot = quat_to_mat(quat)
    rel = np.asarray(points, dtype=np.float64) - np.asarray(pos, dtype=np.float64)[..., None, :]
    return np.einsum("...ji,...kj->...ki", rot, rel)


def body_to_world(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_body`: ``R p + p_i`` for body points (..., K, 3)."""
    rot = quat_to_mat(quat)
    return (
        np.einsum("...ij,...kj->...ki", rot, np.asarray(points, dtype=np.float64))
        + np.asarray(pos, dtype=np.float64)[..., None, :]
    )


def unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Vectors scaled to unit length along the last axis; zero vectors stay zero."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > eps, v / np.maximum(n, eps), 0.0)


def rot90(v: np.ndarray) -> np.ndarray:
    """Planar vectors (..., 2) rotated by +90 degrees."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)
