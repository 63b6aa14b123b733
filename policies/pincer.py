"""The intercept pincer: a heuristic team that cuts a faster evader off along the wall.

A faster evader cannot be run down; it is caught where its escape runs out, and in a walled
arena it ends up sliding along the wall. Each pursuer predicts the evader's path (straight on
at its speed, then sliding along the circle ``wall_offset`` inside the wall, as the evader's
own slide mode does) and finds the earliest point of it that it can reach first (within
``reach`` of it). The pursuer that reaches the forward path soonest blocks it; the next one
takes the reversed path, where the evader goes when the blocker turns it back; any others chase.
Roles come out of each pursuer's own view (itself and its teammates through the link), so the
team is decentralised, as the learned pursuers are. Commands are at the speed limit, steered by
the shared obstacle and wall repulsion (with ``circulation``, turned round an obstacle in the
way) and kept off teammates within ``spacing``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from psto_mj.control.fields import tangent
from psto_mj.policies.base import PursuerView
from psto_mj.policies.heuristics import RepulsionParams, _check_params, _Heuristic, obstacle_repulsion

STEP = 0.1
"""Time step of the predicted evader path, s."""


@dataclass(frozen=True)
class PincerParams:
    """The intercept pincer (docs/baselines.md, "Intercept pincer")."""

    horizon: float = 8.0
    """How far ahead the evader's path is predicted, s (12 s was worse at 1.6 m/s: measured)."""
    reach: float = 0.8
    """A path point counts as reached from this distance, m (inside the 1.4 m capture radius)."""
    wall_offset: float = 1.0
    """The predicted slide runs this far inside the wall, m (the evader's wall guard keeps it ~1 m off)."""
    min_speed: float = 0.5
    """The prediction assumes at least this fraction of the evader's top speed (it dashes off
    from a standstill)."""
    spacing: float = 1.5
    """Teammates closer than this push each other apart, m."""
    spacing_gain: float = 2.0
    """Push at contact, in units of the speed limit (falls linearly to 0 at ``spacing``)."""
    repulsion_gain: float = 0.6
    """Weight of the obstacle and wall repulsion, in units of the speed limit."""
    circulation: float = 0.0
    """Weight of the turn around an obstacle in the way: the repulsion's part against the target
    direction, rotated 90 deg towards the target's side (0: none, the repulsion alone)."""
    repulsion: RepulsionParams = field(default_factory=RepulsionParams)

    def __post_init__(self) -> None:
        _check_params(self)


@numba.njit(cache=True)
def _slide(x0: float, y0: float, ux: float, uy: float, radius: float, steps: int) -> np.ndarray:
    # Scalar arithmetic: the pincer predicts three paths per pursuer every step, and this loop in
    # numpy cost more than the rest of a LiDAR simulation step.
    out = np.empty((steps, 2))
    x, y = x0, y0
    speed = math.hypot(ux, uy)
    for k in range(steps):
        x += ux * STEP
        y += uy * STEP
        r = math.hypot(x, y)
        if r > radius:
            x, y = x * radius / r, y * radius / r
            nx, ny = x / radius, y / radius
            un = ux * nx + uy * ny
            tx, ty = ux - un * nx, uy - un * ny
            tn = math.hypot(tx, ty)
            if tn > 1e-9:
                ux, uy = tx / tn * speed, ty / tn * speed
            else:
                ux, uy = -ny * speed, nx * speed
        out[k, 0], out[k, 1] = x, y
    return out


def slide_path(
    start: np.ndarray, direction: np.ndarray, speed: float, radius: float, steps: int
) -> np.ndarray:
    """(steps, 2) points, one per :data:`STEP`, of a body leaving ``start`` along ``direction``
    at ``speed`` that slides along the circle of ``radius`` once it reaches it."""
    return _path(
        float(start[0]),
        float(start[1]),
        float(direction[0]),
        float(direction[1]),
        speed,
        float(radius),
        int(steps),
    )


def intercept(path: np.ndarray, pos: np.ndarray, speed: float, reach: float) -> tuple[np.ndarray, float]:
    """The first point of ``path`` (one per :data:`STEP`) that a pursuer at ``pos`` flying at
    ``speed`` gets within ``reach`` of no later than the evader, and when (s); the path's last
    point and ``inf`` when none is."""
    x, y, t = _intercept(
        np.ascontiguousarray(path, dtype=np.float64), float(pos[0]), float(pos[1]), speed, reach
    )
    return np.array([x, y]), t


@numba.njit(cache=True)
def _intercept(path: np.ndarray, px: float, py: float, speed: float, reach: float):
    for k in range(path.shape[0]):
        t = (k + 1) * STEP
        if math.hypot(path[k, 0] - px, path[k, 1] - py) - reach <= speed * t:
            return path[k, 0], path[k, 1], t
    return path[-1, 0], path[-1, 1], np.inf


@numba.njit(cache=True)
def _path(x: float, y: float, hx: float, hy: float, speed: float, radius: float, steps: int) -> np.ndarray:
    norm = math.hypot(hx, hy)
    if norm <= 1e-9:
        return _slide(x, y, 0.0, 0.0, radius, steps)
    return _slide(x, y, hx / norm * speed, hy / norm * speed, radius, steps)


# Indices of the parameter vector the kernels read (:func:`pincer_vector`).
_HORIZON, _REACH, _WALL_OFFSET, _MIN_SPEED, _SPACING, _SPACING_GAIN, _REP_GAIN, _CIRCULATION = range(8)


def pincer_vector(p: PincerParams) -> np.ndarray:
    """The parameters as the float vector :func:`pincer_targets` and :func:`pincer_velocity` read."""
    return np.array(
        [
            p.horizon,
            p.reach,
            p.wall_offset,
            p.min_speed,
            p.spacing,
            p.spacing_gain,
            p.repulsion_gain,
            p.circulation,
        ]
    )


@numba.njit(cache=True)
def pincer_targets(
    team: np.ndarray,
    ev_pos: np.ndarray,
    ev_vel: np.ndarray,
    prm: np.ndarray,
    arena_radius: float,
    vp: float,
    evader_speed: float,
) -> np.ndarray:
    """Where each pursuer of ``team`` (N, 2) flies, (N, 2): its role is its rank among the team's
    intercept times on the evader's predicted path (the one that reaches it first blocks, the
    next covers the way back, the others chase)."""
    n = team.shape[0]
    steps = int(round(prm[_HORIZON] / STEP))
    radius = arena_radius - prm[_WALL_OFFSET]
    speed = max(math.hypot(ev_vel[0], ev_vel[1]), prm[_MIN_SPEED] * evader_speed, 0.1)
    hx, hy = ev_vel[0], ev_vel[1]
    if math.hypot(hx, hy) < 0.1:  # standing: it will flee from the team
        hx, hy = ev_pos[0] - team[:, 0].mean(), ev_pos[1] - team[:, 1].mean()
    forward = _path(ev_pos[0], ev_pos[1], hx, hy, speed, radius, steps)
    reach = prm[_REACH]
    hit = np.empty((n, 2))
    t = np.empty(n)
    d = np.empty(n)
    for j in range(n):
        hit[j, 0], hit[j, 1], t[j] = _intercept(forward, team[j, 0], team[j, 1], vp, reach)
        d[j] = math.hypot(forward[-1, 0] - team[j, 0], forward[-1, 1] - team[j, 1])
    out = np.empty((n, 2))
    back = np.empty((0, 2))
    for j in range(n):
        # Rank by intercept time, ties (no intercept within the horizon) by distance to the
        # path's end: every pursuer orders the team the same way from its own view.
        rank = 0
        for q in range(n):
            if q != j and (t[q] < t[j] or (t[q] == t[j] and d[q] < d[j])):
                rank += 1
        if rank == 0:
            out[j] = hit[j]
        elif rank == 1:
            if back.shape[0] == 0:
                back = _path(ev_pos[0], ev_pos[1], -hx, -hy, speed, radius, steps)
            out[j, 0], out[j, 1], _ = _intercept(back, team[j, 0], team[j, 1], vp, reach)
        else:
            out[j, 0], out[j, 1] = ev_pos[0], ev_pos[1]
    return out


@numba.njit(cache=True)
def pincer_velocity(
    team: np.ndarray, target: np.ndarray, rep: np.ndarray, prm: np.ndarray, vp: float
) -> np.ndarray:
    """World-frame command (2,) of pursuer ``team[0]``, before the speed clip: towards ``target``
    at ``vp``, plus the obstacle and wall repulsion ``rep``, the turn round an obstacle in the way
    and the push off teammates."""
    to = target - team[0]
    dist = max(math.hypot(to[0], to[1]), 1e-6)
    v = to / dist * vp + prm[_REP_GAIN] * vp * rep
    if prm[_CIRCULATION] > 0.0:
        # A repulsion straight against the target cancels the attraction and leaves the pursuer
        # hovering behind the obstacle (the potential field's local minimum); turning the
        # opposing part by 90 deg slides it round the obstacle instead.
        against = -(rep[0] * to[0] + rep[1] * to[1]) / dist
        if against > 0.0:
            v = v + prm[_CIRCULATION] * vp * against * tangent(rep, to)
    spacing = prm[_SPACING]
    for j in range(1, team.shape[0]):
        ax, ay = team[0, 0] - team[j, 0], team[0, 1] - team[j, 1]
        d = math.hypot(ax, ay)
        if d < spacing:
            push = prm[_SPACING_GAIN] * vp * (spacing - d) / spacing / max(d, 1e-6)
            v[0] += push * ax
            v[1] += push * ay
    return v


def _team(view: PursuerView) -> np.ndarray:
    return np.ascontiguousarray(np.vstack([view.pos[None], view.mates_pos]), dtype=np.float64)


class PincerPursuer(_Heuristic):
    """Block the evader's predicted path, cover its way back, chase with the rest."""

    name = "pincer"

    def __init__(self, params: PincerParams | None = None) -> None:
        self.params = params or PincerParams()
        self._prm = pincer_vector(self.params)

    def target(self, view: PursuerView) -> np.ndarray:
        """Where this pursuer flies: its role is its rank among the team's intercept times."""
        cfg = self.config
        return pincer_targets(
            _team(view),
            np.asarray(view.evader_pos, dtype=np.float64),
            np.asarray(view.evader_vel, dtype=np.float64),
            self._prm,
            cfg.arena.radius,
            cfg.pursuer_max_speed,
            cfg.evader_speed,
        )[0]

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        cfg = self.config
        rep, _ = obstacle_repulsion(view, cfg.arena.radius, self.params.repulsion)
        target = np.asarray(self.target(view), dtype=np.float64)
        return pincer_velocity(_team(view), target, rep, self._prm, cfg.pursuer_max_speed)
