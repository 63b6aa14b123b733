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
    dx, dy = float(direction[0]), float(direction[1])
    norm = math.hypot(dx, dy)
    ux, uy = (dx / norm * speed, dy / norm * speed) if norm > 1e-9 else (0.0, 0.0)
    return _slide(float(start[0]), float(start[1]), ux, uy, float(radius), int(steps))


def intercept(path: np.ndarray, pos: np.ndarray, speed: float, reach: float) -> tuple[np.ndarray, float]:
    """The first point of ``path`` (one per :data:`STEP`) that a pursuer at ``pos`` flying at
    ``speed`` gets within ``reach`` of no later than the evader, and when (s); the path's last
    point and ``inf`` when none is."""
    t = (np.arange(len(path)) + 1) * STEP
    ok = np.flatnonzero(np.linalg.norm(path - pos, axis=1) - reach <= speed * t)
    return (path[ok[0]], float(t[ok[0]])) if len(ok) else (path[-1], np.inf)


class PincerPursuer(_Heuristic):
    """Block the evader's predicted path, cover its way back, chase with the rest."""

    name = "pincer"

    def __init__(self, params: PincerParams | None = None) -> None:
        self.params = params or PincerParams()

    def target(self, view: PursuerView) -> np.ndarray:
        """Where this pursuer flies: its role is its rank among the team's intercept times."""
        p, cfg = self.params, self.config
        steps = int(round(p.horizon / STEP))
        radius = cfg.arena.radius - p.wall_offset
        speed = max(float(np.linalg.norm(view.evader_vel)), p.min_speed * cfg.evader_speed, 0.1)
        team = np.vstack([view.pos[None], view.mates_pos])
        heading = view.evader_vel
        if np.linalg.norm(heading) < 0.1:  # standing: it will flee from the team
            heading = view.evader_pos - team.mean(axis=0)
        forward = slide_path(view.evader_pos, heading, speed, radius, steps)
        vp = cfg.pursuer_max_speed
        hits = [intercept(forward, q, vp, p.reach) for q in team]
        # Rank by intercept time, ties (no intercept within the horizon) by distance to the
        # path's end: every pursuer orders the team the same way from its own view.
        keys = [(t, float(np.linalg.norm(forward[-1] - q))) for (_, t), q in zip(hits, team, strict=True)]
        rank = sorted(range(len(team)), key=keys.__getitem__).index(0)
        if rank == 0:
            return hits[0][0]
        if rank == 1:
            back = slide_path(view.evader_pos, -heading, speed, radius, steps)
            return intercept(back, view.pos, vp, p.reach)[0]
        return view.evader_pos

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        p, vp = self.params, self.config.pursuer_max_speed
        to = self.target(view) - view.pos
        dist = max(float(np.linalg.norm(to)), 1e-6)
        v = to / dist * vp
        rep, _ = obstacle_repulsion(view, self.config.arena.radius, p.repulsion)
        v = v + p.repulsion_gain * vp * rep
        if p.circulation > 0.0:
            # A repulsion straight against the target cancels the attraction and leaves the
            # pursuer hovering behind the obstacle (the potential field's local minimum); turning
            # the opposing part by 90 deg slides it round the obstacle instead.
            against = -float(rep @ to) / dist
            if against > 0.0:
                v = v + p.circulation * vp * against * tangent(rep, to)
        for mate in view.mates_pos:
            away = view.pos - mate
            d = float(np.linalg.norm(away))
            if d < p.spacing:
                v = v + p.spacing_gain * vp * (p.spacing - d) / p.spacing * away / max(d, 1e-6)
        return v
