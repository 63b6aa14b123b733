"""The lookahead pincer: the intercept pincer improved by rolling the evader's own model forward.

A rollout policy (one step of policy iteration on a model): every control step, each pursuer in
turn tries a few headings, each held for ``hold`` seconds, after which the whole team flies the
pincer (:mod:`psto_mj.policies.pincer`). The evader is simulated by its own kernel
(:func:`psto_mj.tasks.evader._evader_kernel`) on the true obstacle boxes, with the collision
guard wherever the task has one, and every drone's velocity follows its command with the
first-order lag measured on the simulator. The heading whose rollout captures soonest wins; the
pincer's own command is kept unless another captures at least ``margin`` seconds sooner, so the
team is never predicted to do worse than the pincer. Pursuers choose one after another, each
against the choices already made (multi-agent rollout), which keeps the cost linear in the team
size. The team's plan is made once a step from every pursuer's own state and the evader's
estimate, what each of them could compute from what the link shares.

It is privileged: it reads the obstacle boxes from the task's global state and knows the
evader's policy. It is a demonstrator for the privileged teacher, not an on-board heuristic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from psto_mj.control.fields import arena_repulsion
from psto_mj.control.guard import _guard_kernel
from psto_mj.models.constants import airframe
from psto_mj.policies.base import PursuerView, obstacle_centres, pursuer_views
from psto_mj.policies.heuristics import _check_params, _Heuristic
from psto_mj.policies.pincer import (
    PincerParams,
    PincerPursuer,
    pincer_targets,
    pincer_vector,
    pincer_velocity,
)
from psto_mj.tasks.config import TaskConfig
from psto_mj.tasks.evader import APFEvader, _evader_kernel

PURSUER_LAG = 0.156
"""Fraction of the gap between command and velocity a pursuer closes per 0.1 s step (tau 0.59 s),
fitted to pursuers flying the pincer (2-vs-1, 6 obstacles, 1.6 m/s; velocity error 0.03 m/s rms)."""
EVADER_LAG = 0.143
"""The same for the evader (tau 0.65 s; 0.08 m/s rms)."""
MISS = 1.0e4
"""Cost of a rollout that ends in a collision or the evader's escape."""


@dataclass(frozen=True)
class LookaheadParams:
    """The lookahead pincer (docs/baselines.md, "Lookahead pincer")."""

    horizon: float = 12.0
    """How far each rollout looks ahead, s."""
    hold: float = 1.0
    """How long a tried heading is held before the rollout hands over to the pincer, s."""
    headings: int = 8
    """Headings tried per pursuer, evenly spaced round the circle."""
    relative: int = 0
    """0: the headings are fixed in the world (east, north-east, ...); 1: they turn with each
    pursuer's pincer command, the first along it. Turned, the choice is the same in a rotated
    world (a function of the state without the compass's steps), which a clone can follow."""
    margin: float = 0.2
    """Seconds a heading's rollout must capture sooner than the pincer's to be chosen."""
    temperature: float = 0.0
    """Above 0: the command is the softmin blend (this temperature, s) of the candidates' commands
    by their rollout costs, not the best one alone: smoother labels for a clone to fit."""
    model_dt: float = 0.2
    """Time step of the rollouts, s (coarser than the 0.1 s policy step: twice the horizon for
    the same cost)."""
    pincer: PincerParams = field(default_factory=PincerParams)

    def __post_init__(self) -> None:
        _check_params(self)


@numba.njit(cache=True)
def _rollout(p0, vp0, e0, ve0, ev_state, centres, plan, prm, wprm, ev_prm, guard, bound):
    """Seconds until capture; ``MISS`` for a collision (with a box, the wall or a teammate) or an
    escape; the horizon plus the time the closest pursuer needs to cover its distance at its speed
    limit when none of these happens. A rollout still running at time ``bound`` stops there and
    returns it (it cannot win any more).

    plan: (N, 3) per pursuer a heading (x, y) and the model steps it is held before the pincer
    flies (0: the pincer from the start).
    wprm: arena radius, obstacle half side, vp, evader speed, capture radius, model dt, pursuer
    lag, evader lag (per model step), hold steps, horizon steps, eta, rho0, body radius, footprint.
    guard: pursuers guarded (0/1), evader guarded (0/1), margin, time constant.
    """
    radius, half, vp, ve, r_cap, dt = wprm[0], wprm[1], wprm[2], wprm[3], wprm[4], wprm[5]
    lag_p, lag_e, horizon = wprm[6], wprm[7], int(wprm[9])
    eta, rho0, body, foot = wprm[10], wprm[11], wprm[12], wprm[13]
    n = p0.shape[0]
    p, v, e, w = p0.copy(), vp0.copy(), e0.copy(), ve0.copy()
    state = ev_state.copy()
    rand = np.full(2, 0.5)
    cmd, guarded = np.empty((n, 2)), np.empty((n, 2))
    team = np.empty((n, 2))
    ev_cmd, ev_out = np.empty((1, 2)), np.empty((1, 2))
    reach_p = guard[2] + vp * guard[3]
    reach_e = guard[2] + ve * guard[3]
    d_min = np.inf
    for k in range(horizon):
        d_min = np.inf
        for j in range(n):
            d_min = min(d_min, math.hypot(p[j, 0] - e[0], p[j, 1] - e[1]))
        if d_min < r_cap:
            return k * dt
        if k * dt >= bound:
            return bound
        targets = pincer_targets(p, e, w, prm, radius, vp, ve)
        for j in range(n):
            if k < plan[j, 2]:
                cmd[j, 0], cmd[j, 1] = plan[j, 0] * vp, plan[j, 1] * vp
                continue
            team[0] = p[j]
            m = 1
            for q in range(n):
                if q != j:
                    team[m] = p[q]
                    m += 1
            rep, _ = arena_repulsion(p[j], centres, half, radius, eta, rho0, body)
            c = pincer_velocity(team, targets[j], rep, prm, vp)
            s = math.hypot(c[0], c[1])
            if s > vp:
                c = c * (vp / s)
            cmd[j] = c
        if guard[0] > 0.5:
            _guard_kernel(cmd, p, centres, half, radius, foot, guard[2], guard[3], reach_p, guarded)
            cmd[:] = guarded
        ex, ey, _ = _evader_kernel(e, w, p, centres, ev_prm, state, rand)
        if guard[1] > 0.5:
            ev_cmd[0, 0], ev_cmd[0, 1] = ex, ey
            _guard_kernel(
                ev_cmd, e.reshape(1, 2), centres, half, radius, foot, guard[2], guard[3], reach_e, ev_out
            )
            ex, ey = ev_out[0, 0], ev_out[0, 1]
        for j in range(n):
            for a in range(2):
                v_new = v[j, a] + lag_p * (cmd[j, a] - v[j, a])
                p[j, a] += 0.5 * dt * (v[j, a] + v_new)
                v[j, a] = v_new
            if arena_repulsion(p[j], centres, half, radius, eta, rho0, foot)[1] < 0.0:
                return MISS
        for j in range(n):  # two pursuers touching: a collision too
            for q in range(j + 1, n):
                if math.hypot(p[j, 0] - p[q, 0], p[j, 1] - p[q, 1]) < 2.0 * foot:
                    return MISS
        wx, wy = w[0] + lag_e * (ex - w[0]), w[1] + lag_e * (ey - w[1])
        e[0] += 0.5 * dt * (w[0] + wx)
        e[1] += 0.5 * dt * (w[1] + wy)
        w[0], w[1] = wx, wy
        if math.hypot(e[0], e[1]) > radius:
            return MISS
    return horizon * dt + d_min / vp


@numba.njit(cache=True)
def _plan(p, vp, e, ve, ev_state, centres, headings, margin, temperature, prm, wprm, ev_prm, guard):
    """(N, 3) plan and (N, 1 + H) weights of the pincer's command and of each of the pursuer's
    headings (N, H, 2): pursuers choose in turn, each against the choices made before it.
    Temperature 0: all weight on the choice; above it, the softmin of the rollout costs (the
    pincer's less the margin)."""
    n, n_h = p.shape[0], headings.shape[1]
    hold = wprm[8]
    plan = np.zeros((n, 3))
    weights = np.zeros((n, n_h + 1))
    no_bound = 2.0 * MISS
    base = -1.0
    for i in range(n):
        # Pursuers before this one that kept the pincer leave the plan as it was: reuse its cost.
        if base < 0.0:
            base = _rollout(p, vp, e, ve, ev_state, centres, plan, prm, wprm, ev_prm, guard, no_bound)
        costs = np.empty(n_h + 1)
        costs[0] = base - margin
        best, choice = costs[0], -1
        for h in range(n_h):
            plan[i, 0], plan[i, 1], plan[i, 2] = headings[i, h, 0], headings[i, h, 1], hold
            # A rollout that can no longer win (or, with a temperature, weigh) stops early.
            bound = best + 4.0 * temperature
            costs[h + 1] = _rollout(p, vp, e, ve, ev_state, centres, plan, prm, wprm, ev_prm, guard, bound)
            if costs[h + 1] < best:
                best, choice = costs[h + 1], h
        if temperature > 0.0:
            for c in range(n_h + 1):
                weights[i, c] = math.exp(-(costs[c] - best) / temperature)
            weights[i] /= weights[i].sum()
        else:
            weights[i, choice + 1] = 1.0
        if choice >= 0:
            plan[i, 0], plan[i, 1], plan[i, 2] = headings[i, choice, 0], headings[i, choice, 1], hold
            base = best
        else:
            plan[i] = 0.0
    return plan, weights


class LookaheadPincer(_Heuristic):
    """The pincer, each heading it could fly instead tried on a model of the evader."""

    name = "lookahead"

    def __init__(self, params: LookaheadParams | None = None) -> None:
        self.params = params or LookaheadParams()
        self._pincer = PincerPursuer(self.params.pincer)
        self._prm = pincer_vector(self.params.pincer)
        angles = 2.0 * np.pi * np.arange(self.params.headings) / self.params.headings
        self._compass = np.stack([np.cos(angles), np.sin(angles)], axis=1)

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        self._pincer.reset(config)
        c, p, rep = config, self.params, self.params.pincer.repulsion
        dt = p.model_dt
        half = c.arena.obstacle_size / 2
        lag = 1.0 - (1.0 - np.array([PURSUER_LAG, EVADER_LAG])) ** (dt / c.control_dt)
        self._wprm = np.array(
            [
                c.arena.radius,
                half,
                c.pursuer_max_speed,
                c.evader_speed,
                c.capture_radius,
                dt,
                lag[0],
                lag[1],
                round(p.hold / dt),
                round(p.horizon / dt),
                rep.eta,
                rep.rho0,
                rep.body_radius,
                airframe().footprint_radius,
            ]
        )
        e = c.evader
        model = APFEvader(e, c.evader_speed, c.arena.radius, half, c.capture_radius, c.pursuer_max_speed, dt)
        self._ev_prm = model.kernel_params
        g = c.guard
        self._guard = np.array([float(g.enabled), float(e.brake), g.margin, g.time_constant])
        self._ev_heading = np.array([1.0, 0.0])
        self._weights = np.zeros((c.num_pursuers, self.params.headings + 1))
        self._weights[:, 0] = 1.0  # no plan yet: the pincer's own command

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        cfg = self.config
        views = pursuer_views(obs, cfg, self.params.pincer.repulsion.min_width)
        seen = [v for v in views if v.evader_pos is not None]
        if seen:  # else every pursuer keeps its last command (the shared loop)
            ev_pos, ev_vel = seen[0].evader_pos, seen[0].evader_vel
            speed = float(np.linalg.norm(ev_vel))
            if speed > 0.2 * max(cfg.evader_speed, 1e-6):
                self._ev_heading = ev_vel / speed
            h = self._ev_heading
            # The evader's internal state as far as it can be told from outside: its heading, no
            # sliding side chosen yet, fleeing (it wanders only with every pursuer far away).
            ev_state = np.array([h[0], h[1], h[0], h[1], 0.5, 0.0, 2.0])
            p = np.array([v.pos for v in views])
            vel = np.array([v.vel for v in views])
            centres = np.ascontiguousarray(obstacle_centres(obs["global_state"], cfg.arena.radius))
            self._headings = (
                self._turned(views)
                if self.params.relative
                else (np.broadcast_to(self._compass, (len(views), *self._compass.shape)).copy())
            )
            _, self._weights = _plan(
                p, vel, np.asarray(ev_pos, float), np.asarray(ev_vel, float), ev_state, centres,
                self._headings, self.params.margin, self.params.temperature, self._prm, self._wprm,
                self._ev_prm, self._guard,
            )  # fmt: skip
        return self._commands(views)

    @property
    def choice(self) -> np.ndarray:
        """Each pursuer's candidate of most weight in the last plan: -1 the pincer's own command,
        else the index of its heading."""
        return self._weights.argmax(axis=1) - 1

    def _turned(self, views: list[PursuerView]) -> np.ndarray:
        """(N, H, 2) the compass turned onto each pursuer's pincer command: onto the bearing to
        the evader where that command is too slow to have a direction, unturned where the
        pursuer does not see the evader."""
        out = np.empty((len(views), *self._compass.shape))
        c, s = self._compass[:, 0], self._compass[:, 1]
        for i, view in enumerate(views):
            d = self._pincer.velocity(i, view) if view.evader_pos is not None else np.zeros(2)
            if np.linalg.norm(d) < 1e-3 and view.evader_pos is not None:
                d = np.asarray(view.evader_pos, float) - view.pos
            n = float(np.linalg.norm(d))
            ux, uy = (d / n) if n > 1e-9 else (1.0, 0.0)
            out[i, :, 0] = c * ux - s * uy
            out[i, :, 1] = s * ux + c * uy
        return out

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        """The blend of this step's plan: the headings' commands and the pincer's own, clipped."""
        vp = self.config.pursuer_max_speed
        w = self._weights[i]
        v_world = w[1:] @ self._headings[i] * vp
        if w[0] > 0.0:
            own = self._pincer.velocity(i, view)
            s = float(np.linalg.norm(own))
            if s > vp:
                own = own * vp / s
            v_world = v_world + w[0] * own
        return v_world
