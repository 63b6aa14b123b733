"""The evader's policy: a multi-modal artificial potential field with tangential fields.

Modes (shared/BASELINES.md, scaled to a 9 m arena), always at the evader's own speed:

- **wander**: every pursuer far (panic below ``panic_wander``): a heading within +-90 deg
  of the current one, held 1.0-1.4 s, bent away from walls and obstacles;
- **slip**: two pursuers within ``slip_radius`` and the evader reaches each one's projection
  on their bisector before that pursuer can close to the capture radius: dash between them;
- **flee**: away from the pursuers within ``sense_radius`` (inverse-square weighted), plus
  Khatib repulsion from obstacles and the wall;
- **slide**: when the repulsion cancels the escape direction (cornered against a wall or an
  obstacle), move along the tangent of the repulsion instead: wall-following and obstacle
  sliding. The side is kept (hysteresis) until a pursuer comes within ``switch_distance`` and
  the other side escapes better; repulsion is added back when clearance drops below
  ``wall_guard``.

The evader is privileged: it sees true positions of pursuers and obstacle boxes.
"""

from __future__ import annotations

import numpy as np

from psto_mj.fields import box_clearance_dirs, eta_for_unit_force, repulsion, wall_clearance
from psto_mj.geometry import rot90, unit
from psto_mj.tasks.config import EvaderConfig

MODES = ("wander", "slip", "flee", "slide")


class APFEvader:
    """Stateful evader controller returning world-frame planar velocity commands.

    Args:
        config: field parameters.
        speed: evader speed, m/s.
        arena_radius: wall radius, m.
        obstacle_half: half side of the box obstacles, m.
        capture_radius: the pursuers' capture radius, m (used by the slip test).
        pursuer_speed: the pursuers' speed limit, m/s (used by the slip test).
        dt: policy period, s.
    """

    def __init__(
        self,
        config: EvaderConfig,
        speed: float,
        arena_radius: float,
        obstacle_half: float,
        capture_radius: float,
        pursuer_speed: float,
        dt: float,
    ) -> None:
        self.cfg = config
        self.speed = float(speed)
        self.arena_radius = arena_radius
        self.obstacle_half = obstacle_half
        self.capture_radius = capture_radius
        self.pursuer_speed = pursuer_speed
        self.dt = dt
        self.eta = eta_for_unit_force(config.rho_unit, config.rho0)
        self.mode = "wander"
        self._heading = np.array([1.0, 0.0])
        self._wander_dir = np.array([1.0, 0.0])
        self._wander_left = 0.0
        self._side = 0.0  # +1 / -1 once a sliding side is chosen
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator, heading: np.ndarray | None = None) -> None:
        """Start a new episode with its own random stream."""
        self._rng = rng
        self._heading = unit(np.asarray(heading if heading is not None else (1.0, 0.0), dtype=np.float64))
        self._wander_dir = self._heading.copy()
        self._wander_left = 0.0
        self._side = 0.0
        self.mode = "wander"

    def __call__(
        self, x: np.ndarray, v: np.ndarray, pursuers: np.ndarray, obstacles: np.ndarray
    ) -> np.ndarray:
        """Velocity command (2,) for evader position ``x`` / velocity ``v`` (2,), pursuer positions
        (N, 2) and obstacle centres (K, 2)."""
        cfg = self.cfg
        x = np.asarray(x, dtype=np.float64)
        if float(np.linalg.norm(v)) > 0.2 * max(self.speed, 1e-6):
            self._heading = unit(np.asarray(v, dtype=np.float64))
        rel = x[None, :] - np.asarray(pursuers, dtype=np.float64).reshape(-1, 2)
        dist = np.linalg.norm(rel, axis=-1)
        d_min = float(dist.min()) if len(dist) else np.inf

        clear_w, away_w = wall_clearance(x, self.arena_radius, cfg.body_radius)
        clear_o, away_o = box_clearance_dirs(x, obstacles, self.obstacle_half, cfg.body_radius)
        clear = np.concatenate([[clear_w], clear_o])
        away = np.vstack([away_w[None], away_o])
        f_rep = repulsion(clear, away, self.eta, cfg.rho0)
        min_clear = float(clear.min())

        panic = (np.exp(1.0 - d_min / cfg.sense_radius) - 1.0) / (np.e - 1.0)
        if panic < cfg.panic_wander:
            direction = self._wander(f_rep)
        else:
            direction = self._slip(x, pursuers, dist)
            if direction is None:
                direction = self._flee_or_slide(rel, dist, d_min, f_rep, min_clear)
        if not np.any(direction):
            direction = self._heading
        return self.speed * unit(direction)

    def _wander(self, f_rep: np.ndarray) -> np.ndarray:
        self.mode = "wander"
        self._side = 0.0
        self._wander_left -= self.dt
        if self._wander_left <= 0.0:
            turn = self._rng.uniform(-np.pi / 2, np.pi / 2)
            c, s = np.cos(turn), np.sin(turn)
            h = self._heading
            self._wander_dir = np.array([c * h[0] - s * h[1], s * h[0] + c * h[1]])
            self._wander_left = self._rng.uniform(*self.cfg.wander_hold)
        return unit(self._wander_dir) + f_rep

    def _slip(self, x: np.ndarray, pursuers: np.ndarray, dist: np.ndarray) -> np.ndarray | None:
        near = np.flatnonzero(dist < self.cfg.slip_radius)
        if len(near) < 2:
            return None
        c1, c2 = near[np.argsort(dist[near])[:2]]
        to1, to2 = pursuers[c1] - x, pursuers[c2] - x
        e = unit(to1 + to2)
        if not np.any(e):
            return None
        for to in (to1, to2):
            along = float(np.dot(to, e))
            lateral = float(np.linalg.norm(to - along * e))
            t_evader = max(along, 0.0) / max(self.speed, 1e-6)
            t_pursuer = (lateral - self.capture_radius) / self.pursuer_speed
            if t_evader >= t_pursuer:
                return None
        self.mode = "slip"
        return e

    def _flee_or_slide(
        self, rel: np.ndarray, dist: np.ndarray, d_min: float, f_rep: np.ndarray, min_clear: float
    ) -> np.ndarray:
        cfg = self.cfg
        close = dist < cfg.sense_radius
        f_esc = unit((rel[close] / np.maximum(dist[close], 1e-6)[:, None] ** 2).mean(axis=0))
        if float(np.dot(f_esc, f_esc + f_rep)) >= 0.0:
            self.mode = "flee"
            self._side = 0.0
            return f_esc + f_rep
        # Cornered: slide along the obstacle or wall.
        self.mode = "slide"
        base = rot90(unit(f_rep))  # counter-clockwise around what repels
        if self._side == 0.0:
            self._side = 1.0 if float(np.dot(base, self._heading)) >= 0 else -1.0
        elif (
            d_min < cfg.switch_distance
            and float(np.dot(base, f_esc)) * -self._side > float(np.dot(base, f_esc)) * self._side
        ):
            self._side = -self._side
        n = self._side * base
        if min_clear < cfg.wall_guard:
            return n + unit(f_rep) * (cfg.wall_guard - min_clear) / cfg.wall_guard
        return n
