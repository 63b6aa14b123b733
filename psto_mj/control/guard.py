"""Collision prevention for velocity commands: the speed towards a surface shrinks with its clearance.

Flight stacks put this layer between the planner and the velocity loop (PX4's collision
prevention, for one, limits setpoints with its range sensors). For every surface near a drone
(the arena wall, the box obstacles, and its teammates) with clearance ``c`` from the drone's
footprint and unit normal ``n`` pointing away from it, the guarded command ``v`` keeps

    -v . n <= (c - margin) / time_constant,

a first-order barrier: the allowed approach speed falls linearly to zero at ``margin`` and turns
into a retreat inside it. Two teammates closing on each other both cut, so each keeps half the
allowance (time constant doubled). Motion along a surface is untouched, so a pursuer still slides along
the wall after the evader; only the component into the surface is cut, by the least that meets
each bound. With the velocity loop's ~0.5 s lag, a time constant of 1 s keeps the approach
well damped (the clearance obeys c'' + c'/tau_v + (c - margin)/(tau_v tau) = 0, damping ~0.7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from psto_mj.control.controllers import clip_speed
from psto_mj.control.fields import box_clearance_dirs, wall_clearance
from psto_mj.validation import check_bool, check_positive, check_real

PASSES = 3
"""Sweeps over the bounds: in a corner, cutting one approach can break another's bound."""


@dataclass(frozen=True)
class GuardConfig:
    """Collision prevention on the pursuers' velocity commands (off: commands pass unchanged)."""

    enabled: bool = False
    margin: float = 0.15
    """Clearance the guard holds between the footprint and a surface, m."""
    time_constant: float = 1.0
    """Approach speed allowed per metre of clearance beyond the margin is 1 / time_constant, s."""

    def __post_init__(self) -> None:
        o = "GuardConfig"
        check_bool(o, "enabled", self.enabled)
        check_real(o, "margin", self.margin, 0.0, 2.0)
        check_positive(o, ("time_constant", self.time_constant))


@numba.njit(cache=True)
def _bound(vx, vy, nx, ny, clearance, margin, tau):
    """(vx, vy) with its approach along -n cut to (clearance - margin) / tau."""
    excess = -(vx * nx + vy * ny) - (clearance - margin) / tau
    if excess > 0.0:
        vx += excess * nx
        vy += excess * ny
    return vx, vy


@numba.njit(cache=True)
def _guard_kernel(v, pos, centers, half, radius, footprint, margin, tau, reach, out):
    n = v.shape[0]
    for i in range(n):
        x = pos[i]
        # The surfaces once per drone (its position is fixed while its command is cut): the wall,
        # the boxes, and the teammates as points 2 footprints wide. A zero direction (a centre
        # exactly on a box's or a teammate's) bounds nothing.
        mates = np.empty((n - 1, 2))
        mates[:i], mates[i:] = pos[:i], pos[i + 1 :]
        clear_w, away_w = wall_clearance(x, radius, footprint)
        clear_b, away_b = box_clearance_dirs(x, centers, half, footprint)
        clear_m, away_m = box_clearance_dirs(x, mates, 0.0, 2.0 * footprint)
        k = 1 + len(clear_b) + len(clear_m)
        clear, away, taus = np.empty(k), np.empty((k, 2)), np.full(k, tau)
        clear[0], away[0] = clear_w, away_w
        clear[1 : 1 + len(clear_b)], away[1 : 1 + len(clear_b)] = clear_b, away_b
        clear[1 + len(clear_b) :], away[1 + len(clear_b) :] = clear_m, away_m
        taus[1 + len(clear_b) :] = 2.0 * tau  # both teammates cut: each takes half the allowance
        vx, vy = v[i, 0], v[i, 1]
        for _ in range(PASSES):
            for s in range(k):
                if clear[s] < reach:
                    vx, vy = _bound(vx, vy, away[s, 0], away[s, 1], clear[s], margin, taus[s])
        out[i, 0], out[i, 1] = vx, vy


def guard_velocity(
    v: np.ndarray,
    pos: np.ndarray,
    obstacles: np.ndarray,
    obstacle_half: float,
    arena_radius: float,
    footprint: float,
    config: GuardConfig,
    max_speed: float,
) -> np.ndarray:
    """Guarded world-frame planar commands (N, 2) for drones at ``pos`` (N, 2), each also kept
    off the others.

        ``obstacles``: (K, 2) centres of axis-aligned square boxes of half size ``obstacle_half``;
        the wall is the circle of ``arena_radius`` (a polygon tangent to it from outside is no
        closer anywhere). ``footprint``: the drone's planar radius. Only surfaces within the reach
        of a ``max_speed`` approach can bind, so the others are skipped; a retreat added to a
        command is clipped back to ``max_speed``.
    """
    v = np.ascontiguousarray(v, dtype=np.float64).reshape(-1, 2)
    pos = np.ascontiguousarray(pos, dtype=np.float64)[:, :2]
    centers = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 2)
    out = np.empty_like(v)
    reach = config.margin + max_speed * config.time_constant
    _guard_kernel(
        v,
        pos,
        centers,
        obstacle_half,
        arena_radius,
        footprint,
        config.margin,
        config.time_constant,
        reach,
        out,
    )
    return clip_speed(out, max_speed)
