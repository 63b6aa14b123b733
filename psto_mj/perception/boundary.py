"""Analytic ray casting against the arena's boundary wall and the floor (no MuJoCo).

The wall is the regular polygon the arena builds (``segments`` inner faces tangent to the
circle of ``radius``, ``height`` tall), so these ranges are identical to MuJoCo's ray casts
against those box geoms, only cheaper. The simulator's LiDAR uses this for the wall and the
floor; the sim-to-real replay uses the same function to inject the virtual boundary into
real point clouds as artificial points.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _offset(segments):
    """Row of face 0 in the normal table. Inside, :func:`_cast` visits faces k0 - 2 .. k0 + 2
    with |k0| <= segments / 2 (k0 from atan2); outside, faces 0 .. segments - 1."""
    return segments // 2 + 3


@numba.njit(cache=True)
def _face_normal_table(segments, out) -> None:
    """out[k + _offset(segments)] = (cos, sin) of face k's normal angle ``k * step`` for every k
    :func:`_cast` visits, each evaluated exactly as a scalar call would."""
    step = 2.0 * math.pi / segments
    offset = _offset(segments)
    for j in range(out.shape[0]):
        a = (j - offset) * step
        out[j, 0] = math.cos(a)
        out[j, 1] = math.sin(a)


_NORMALS: dict[int, np.ndarray] = {}


def _face_normals(segments: int) -> np.ndarray:
    """The normal table of a ``segments``-face wall, built once per face count:
    looking the normals up instead of evaluating cos and sin in every ray's loop is what makes the
    cast cheap (about 4x)."""
    table = _NORMALS.get(segments)
    if table is None:
        # Rows for k from -_offset to segments + _offset - 1 cover both ranges of _offset's doc.
        table = np.empty((segments + 2 * _offset(segments), 2))
        _face_normal_table(segments, table)
        table.flags.writeable = False
        _NORMALS[segments] = table
    return table


@numba.njit(cache=True)
def _cast(origin, dirs, radius, segments, height, floor, normals, out) -> None:
    """Nearest hit distance per ray (inf if none) with the wall polygon and the floor z=0;
    ``normals`` is :func:`_face_normals`'s table."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    step = 2.0 * math.pi / segments
    offset = _offset(segments)
    inside = ox * ox + oy * oy < radius * radius
    for i in range(dirs.shape[0]):
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        best = np.inf
        if floor and dz < 0.0 and oz > 0.0:
            best = -oz / dz
        dh2 = dx * dx + dy * dy
        if dh2 > 1e-18:
            if inside:
                # Exit through the inscribed circle first; the polygon face containing the exit
                # point is within two faces of that angle (the annulus between inscribed and
                # circumscribed circles is at most one face long along any ray).
                b = ox * dx + oy * dy
                c = ox * ox + oy * oy - radius * radius
                t_c = (-b + math.sqrt(b * b - dh2 * c)) / dh2
                ang = math.atan2(oy + t_c * dy, ox + t_c * dx)
                k0 = int(math.floor(ang / step + 0.5))
                lo, hi = k0 - 2, k0 + 3
            else:
                lo, hi = 0, segments
            t_wall = np.inf
            for k in range(lo, hi):
                nx, ny = normals[k + offset, 0], normals[k + offset, 1]
                den = nx * dx + ny * dy
                if den > 1e-12:
                    t = (radius - (nx * ox + ny * oy)) / den
                    if 0.0 <= t < t_wall:
                        t_wall = t
            if t_wall < best:
                z = oz + t_wall * dz
                if 0.0 <= z <= height:
                    best = t_wall
        out[i] = best


def cast_boundary(
    origin: np.ndarray,
    directions: np.ndarray,
    radius: float,
    segments: int,
    height: float,
    center: tuple[float, float] = (0.0, 0.0),
    floor: bool = True,
) -> np.ndarray:
    """Distances (R,) along unit world-frame ``directions`` (R, 3) from ``origin`` (3,) to the
    wall polygon (centred at ``center``) or the floor; ``inf`` where a ray hits neither."""
    o = np.asarray(origin, dtype=np.float64).copy()
    o[0] -= center[0]
    o[1] -= center[1]
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.empty(len(d))
    segments = int(segments)
    _cast(o, d, float(radius), segments, float(height), bool(floor), _face_normals(segments), out)
    return out
