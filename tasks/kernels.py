"""Compiled per-step computations of the pursuit task: terminal events, privileged state.

Both run every control step, so they are numba kernels on the task's arrays: positions and
velocities (N+1, 3) with the evader last, MuJoCo's ``qpos`` / ``qvel`` and warning counters.
"""

from __future__ import annotations

import math

import mujoco
import numba
import numpy as np

from psto_mj.tasks.config import MAX_OBSTACLES, MAX_PURSUERS

DIVERGENCE_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQACC),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
)
DIVERGENCE_IDX = np.array(DIVERGENCE_WARNINGS)
OUTCOME_CODES = ("running", "error", "collision", "capture", "escape")


@numba.njit(cache=True)
def outcome_code(pos, n, qpos, qvel, warnings, warnings0, collided, capture_radius, arena_radius) -> int:
    """Terminal events in priority order (index into :data:`OUTCOME_CODES`): a diverged or non-finite
    state, a pursuer collision, a capture, the evader outside the arena; 0 while none."""
    count = 0
    for w in DIVERGENCE_IDX:
        count += warnings[w]
    if count > warnings0:
        return 1
    for x in qpos:
        if not math.isfinite(x):
            return 1
    for x in qvel:
        if not math.isfinite(x):
            return 1
    for i in range(n):
        if collided[i]:
            return 2
    r2 = capture_radius * capture_radius
    for i in range(n):
        d2 = 0.0
        for k in range(3):
            d2 += (pos[i, k] - pos[n, k]) ** 2
        if d2 < r2:
            return 3
    if pos[n, 0] ** 2 + pos[n, 1] ** 2 > arena_radius * arena_radius:
        return 4
    return 0


_TEAM0 = 12
_OBST0 = _TEAM0 + 5 * (MAX_PURSUERS - 1)
_SCAL0 = _OBST0 + 3 * MAX_OBSTACLES
GLOBAL_STATE_DIM = _SCAL0 + 5
"""Per-agent privileged state: index one-hot, own pos/vel, evader rel pos/vel, teammates
(rel pos/vel + mask), obstacles (rel pos + mask), and scalars (wall distance, team size,
time, capture radius, evader speed). Lengths in arena radii, speeds in m/s."""
GLOBAL_STATE_SLICES = {
    "index": slice(0, 4),
    "own": slice(4, 8),
    "evader": slice(8, _TEAM0),
    "teammates": slice(_TEAM0, _OBST0),
    "obstacles": slice(_OBST0, _SCAL0),
    "scalars": slice(_SCAL0, GLOBAL_STATE_DIM),
}
"""Where each part of a ``global_state`` row lies (teammates: 5 per slot, obstacles: 3)."""


@numba.njit(cache=True)
def global_state_rows(pos, vel, obstacles, scale, scalars, out) -> None:
    """Row i: one-hot i, own pos / vel, evader rel pos / vel, teammates (rel pos, vel, mask) in
    index order, obstacles (rel pos, mask), wall distance, team size, time, capture radius,
    evader speed. Positions in arena radii."""
    n = out.shape[0]
    for i in range(n):
        row = out[i]
        row[i] = 1.0
        px, py = pos[i, 0], pos[i, 1]
        row[4], row[5], row[6], row[7] = px / scale, py / scale, vel[i, 0], vel[i, 1]
        row[8], row[9] = (pos[n, 0] - px) / scale, (pos[n, 1] - py) / scale
        row[10], row[11] = vel[n, 0], vel[n, 1]
        k = _TEAM0
        for j in range(n):
            if j != i:
                row[k : k + 5] = (
                    (pos[j, 0] - px) / scale,
                    (pos[j, 1] - py) / scale,
                    vel[j, 0],
                    vel[j, 1],
                    1.0,
                )
                k += 5
        k = _OBST0
        for o in range(obstacles.shape[0]):
            row[k : k + 3] = ((obstacles[o, 0] - px) / scale, (obstacles[o, 1] - py) / scale, 1.0)
            k += 3
        k = _SCAL0
        row[k] = (scale - math.sqrt(px * px + py * py)) / scale
        row[k + 1] = n / MAX_PURSUERS
        row[k + 2] = scalars[0]
        row[k + 3] = scalars[1] / scale
        row[k + 4] = scalars[2]


@numba.njit(cache=True)
def planar_clearance(pos, obstacles, half_size, arena_radius, out) -> None:
    """``out[i]``: pursuer i's planar distance to the nearest obstacle surface or the wall.

    What the LiDAR's nearest return measures, without rays: the reward's safety term reads it
    when perception is off. ``pos`` (N, >=2), ``obstacles`` (K, 2) box centres, boxes of half side
    ``half_size``; negative inside a box.
    """
    for i in range(out.shape[0]):
        x, y = pos[i, 0], pos[i, 1]
        best = arena_radius - math.sqrt(x * x + y * y)
        for k in range(obstacles.shape[0]):
            dx = abs(x - obstacles[k, 0]) - half_size
            dy = abs(y - obstacles[k, 1]) - half_size
            outside = math.sqrt(max(dx, 0.0) ** 2 + max(dy, 0.0) ** 2)
            d = outside + min(max(dx, dy), 0.0)
            if d < best:
                best = d
        out[i] = best
