"""The evader's policy: a multi-modal artificial potential field with tangential fields.

Modes (formulas in docs/baselines.md, scaled to a 9 m arena), always at the evader's own speed:

- **wander**: every pursuer far (panic below ``panic_wander``, with a little hysteresis): a
  heading within +-90 deg of the current one, held 1.0-1.4 s, bent away from walls and
  obstacles and mirrored off them when it points into one;
- **slip**: two pursuers within ``slip_radius`` and the evader reaches each one's projection
  on their bisector before that pursuer can close to the capture radius: dash between them;
- **flee**: away from the pursuers within ``sense_radius`` (inverse-square weighted), plus
  Khatib repulsion from obstacles and the wall;
- **slide**: when the repulsion cancels the escape direction (cornered against a wall or an
  obstacle), move along the tangent of the repulsion instead: wall-following and obstacle
  sliding. The side is kept (hysteresis) until a pursuer comes within ``switch_distance`` and
  the other side escapes better; repulsion is added back when clearance drops below
  ``wall_guard``.

The evader is privileged: it sees true positions of pursuers and obstacle boxes. The policy
runs once per control step in a numba kernel (it sits on the simulator's hot path).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from psto_mj.control.fields import arena_repulsion, eta_for_unit_force
from psto_mj.tasks.config import EvaderConfig

MODES = ("wander", "slip", "flee", "slide")
# Kernel state vector: heading (2), wander direction (2), wander time left, sliding side, mode.
_HEADING, _WANDER, _WANDER_LEFT, _SIDE, _MODE = 0, 2, 4, 5, 6
PANIC_HYSTERESIS = 0.05


@numba.njit(cache=True)
def _unit(x: float, y: float) -> tuple[float, float]:
    n = math.sqrt(x * x + y * y)
    return (x / n, y / n) if n > 1e-9 else (0.0, 0.0)


@numba.njit(cache=True)
def _evader_kernel(x, v, pursuers, obstacles, prm, state, rand):
    """One decision: returns (vx, vy, mode index); updates ``state`` in place.

    prm: speed, arena radius, obstacle half size, capture radius, pursuer speed, dt,
    sense radius, slip radius, rho0, eta, body radius, switch distance, panic threshold,
    wall guard, wander hold low, wander hold high. rand: two uniforms in [0, 1).
    """
    speed, radius, half, r_cap, v_p, dt = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    r_s, r_slip, rho0, eta, body, d_switch = prm[6], prm[7], prm[8], prm[9], prm[10], prm[11]
    panic_min, guard, hold_lo, hold_hi = prm[12], prm[13], prm[14], prm[15]

    vn = math.sqrt(v[0] * v[0] + v[1] * v[1])
    if vn > 0.2 * max(speed, 1e-6):
        state[_HEADING], state[_HEADING + 1] = v[0] / vn, v[1] / vn
    hx, hy = state[_HEADING], state[_HEADING + 1]

    n = pursuers.shape[0]
    dist = np.empty(n)
    d_min = np.inf
    for j in range(n):
        dist[j] = math.sqrt((x[0] - pursuers[j, 0]) ** 2 + (x[1] - pursuers[j, 1]) ** 2)
        d_min = min(d_min, dist[j])

    f_rep, min_clear = arena_repulsion(x, obstacles, half, radius, eta, rho0, body)

    panic = (math.exp(1.0 - d_min / r_s) - 1.0) / (math.e - 1.0)
    # Hysteresis: once wandering, keep wandering until panic clearly exceeds the threshold, so
    # the evader does not dither between two modes at the boundary.
    wandering = state[_MODE] == 0.0
    if panic < panic_min or (wandering and panic < panic_min + PANIC_HYSTERESIS):  # ---- wander
        state[_SIDE] = 0.0
        state[_WANDER_LEFT] -= dt
        if state[_WANDER_LEFT] <= 0.0:
            turn = -0.5 * math.pi + math.pi * rand[0]
            c, s = math.cos(turn), math.sin(turn)
            state[_WANDER], state[_WANDER + 1] = c * hx - s * hy, s * hx + c * hy
            state[_WANDER_LEFT] = hold_lo + (hold_hi - hold_lo) * rand[1]
        wx, wy = _unit(state[_WANDER], state[_WANDER + 1])
        rx, ry = _unit(f_rep[0], f_rep[1])
        if wx * rx + wy * ry < 0.0 and f_rep[0] ** 2 + f_rep[1] ** 2 > 0.09:
            # Heading into a wall or obstacle that already pushes back: bounce off it like a
            # billiard ball (mirror about the surface) instead of pressing against it.
            dot = wx * rx + wy * ry
            wx, wy = wx - 2.0 * dot * rx, wy - 2.0 * dot * ry
            state[_WANDER], state[_WANDER + 1] = wx, wy
        dx, dy, mode = wx + f_rep[0], wy + f_rep[1], 0
    else:
        dx, dy, mode = 0.0, 0.0, -1
        # ---- slip between the two nearest pursuers within r_slip
        c1, c2 = -1, -1
        for j in range(n):
            if dist[j] < r_slip:
                if c1 < 0 or dist[j] < dist[c1]:
                    c1, c2 = j, c1
                elif c2 < 0 or dist[j] < dist[c2]:
                    c2 = j
        if c2 >= 0:
            ex, ey = _unit(
                pursuers[c1, 0] + pursuers[c2, 0] - 2 * x[0], pursuers[c1, 1] + pursuers[c2, 1] - 2 * x[1]
            )
            ok = ex != 0.0 or ey != 0.0
            for c in (c1, c2):
                tx, ty = pursuers[c, 0] - x[0], pursuers[c, 1] - x[1]
                along = tx * ex + ty * ey
                lateral = math.sqrt((tx - along * ex) ** 2 + (ty - along * ey) ** 2)
                if max(along, 0.0) / max(speed, 1e-6) >= (lateral - r_cap) / v_p:
                    ok = False
            if ok:
                dx, dy, mode = ex, ey, 1
        if mode < 0:
            # ---- flee, or slide when cornered
            fx, fy = 0.0, 0.0
            for j in range(n):
                if dist[j] < r_s:
                    d2 = max(dist[j], 1e-6) ** 2
                    fx += (x[0] - pursuers[j, 0]) / d2
                    fy += (x[1] - pursuers[j, 1]) / d2
            fx, fy = _unit(fx, fy)
            if fx * (fx + f_rep[0]) + fy * (fy + f_rep[1]) >= 0.0:
                state[_SIDE] = 0.0
                dx, dy, mode = fx + f_rep[0], fy + f_rep[1], 2
            else:
                bx, by = _unit(-f_rep[1], f_rep[0])  # counter-clockwise around what repels
                if state[_SIDE] == 0.0:
                    state[_SIDE] = 1.0 if bx * hx + by * hy >= 0.0 else -1.0
                elif d_min < d_switch and -state[_SIDE] * (bx * fx + by * fy) > state[_SIDE] * (
                    bx * fx + by * fy
                ):
                    state[_SIDE] = -state[_SIDE]
                dx, dy, mode = state[_SIDE] * bx, state[_SIDE] * by, 3
                if min_clear < guard:
                    rx, ry = _unit(f_rep[0], f_rep[1])
                    w = (guard - min_clear) / guard
                    dx, dy = dx + w * rx, dy + w * ry
    ux, uy = _unit(dx, dy)
    if ux == 0.0 and uy == 0.0:
        ux, uy = hx, hy
    state[_MODE] = mode
    return speed * ux, speed * uy, mode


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
        self.cfg = c = config
        self._prm = np.array(
            [
                speed,
                arena_radius,
                obstacle_half,
                capture_radius,
                pursuer_speed,
                dt,
                c.sense_radius,
                c.slip_radius,
                c.rho0,
                eta_for_unit_force(c.rho_unit, c.rho0),
                c.body_radius,
                c.switch_distance,
                c.panic_wander,
                c.wall_guard,
                c.wander_hold[0],
                c.wander_hold[1],
            ],
            dtype=np.float64,
        )
        self._state = np.zeros(7)
        self._rng = np.random.default_rng(0)
        self.mode = "wander"
        self.reset(self._rng)

    @property
    def speed(self) -> float:
        return float(self._prm[0])

    @property
    def kernel_params(self) -> np.ndarray:
        """A copy of the parameter vector the decision kernel reads (for models of the evader
        that run the kernel themselves)."""
        return self._prm.copy()

    def set_conditions(self, speed: float, capture_radius: float) -> None:
        """Change the evader's speed and the capture radius it plans against (next decision on)."""
        self._prm[0], self._prm[3] = float(speed), float(capture_radius)

    def reset(self, rng: np.random.Generator, heading: np.ndarray | None = None) -> None:
        """Start a new episode with its own random stream and initial heading."""
        self._rng = rng
        h = np.asarray(heading if heading is not None else (1.0, 0.0), dtype=np.float64)
        h = h / max(float(np.linalg.norm(h)), 1e-9)
        self._state[:] = (h[0], h[1], h[0], h[1], 0.0, 0.0, 0.0)
        self.mode = "wander"

    def __call__(
        self, x: np.ndarray, v: np.ndarray, pursuers: np.ndarray, obstacles: np.ndarray
    ) -> np.ndarray:
        """Velocity command (2,) for evader position ``x`` / velocity ``v`` (2,), pursuer positions
        (N, 2) and obstacle centres (K, 2)."""
        rand = self._rng.random(2)
        vx, vy, mode = _evader_kernel(
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(v, dtype=np.float64),
            np.ascontiguousarray(pursuers, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 2),
            self._prm,
            self._state,
            rand,
        )
        self.mode = MODES[mode]
        return np.array([vx, vy])
