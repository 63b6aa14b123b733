"""Heuristic pursuers: APF (Khatib), Angelani (collective predation), Janosov (group chasing),
and the intercept pincer (:mod:`psto_mj.policies.pincer`, not one of the paper's baselines).

Formulations as in docs/baselines.md (public implementations of the three papers, scaled
to a 9 m arena, 1.4 m capture radius and 0.8 m/s pursuers); each parameter below names its
source. All three get the same on-board information (see :mod:`psto_mj.policies.base`) and
the same obstacle and wall repulsion (Khatib's potential on the LiDAR obstacle points), which
is how the paper describes them: obstacles "merely as simple repulsive constraints".
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from psto_mj.control.fields import eta_for_unit_force, repulsion, tangent, wall_clearance
from psto_mj.geometry import unit
from psto_mj.policies.base import Controller, PursuerView, pursuer_views, world_to_heading
from psto_mj.tasks.config import TaskConfig
from psto_mj.validation import check_choice, check_int, check_positive, check_real

_MAY_BE_ZERO = (
    "c_v",
    "c_f",
    "c_inter",
    "spacing_offset",
    "wall_start",
    "body_radius",
    "circulation",
    "temperature",
)
"""Weights and offsets that may be 0 (the term or offset switched off)."""


def _check_params(params: Any) -> None:
    """Every numeric field of a parameter dataclass > 0 (>= 0 for :data:`_MAY_BE_ZERO`), and
    ``damping_sign`` +1 or -1, ``relative`` 0 or 1, ``min_width`` a whole number of columns."""
    owner = type(params).__name__
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            continue  # validated on its own creation
        if f.name == "damping_sign":
            check_choice(owner, f.name, value, (1.0, -1.0))
        elif f.name == "relative":
            check_choice(owner, f.name, value, (0, 1))
        elif f.name == "min_width":
            check_int(owner, f.name, value, 1, 120)
        elif f.name in _MAY_BE_ZERO:
            check_real(owner, f.name, value, 0.0, 1e6)
        else:
            check_positive(owner, (f.name, value))


@dataclass(frozen=True)
class RepulsionParams:
    """Obstacle and wall repulsion shared by the heuristics (docs/baselines.md, shared repulsion)."""

    rho0: float = 2.0
    """Influence distance, m (about 2 m in the APF literature)."""
    rho_unit: float = 0.7
    """Clearance of unit force, m (|F_r| = 1 at 0.7 m, eta ~ 0.53 m^3)."""
    body_radius: float = 0.32
    """Clearance is measured from this radius (rotor tips), m."""
    min_width: int = 1
    """LiDAR obstacle clusters narrower than this many columns are ignored (1: none is). A box
    within the repulsion's reach spans many columns; a lone column is most often a spurious
    return, whose repulsion at a random short range jerks the command for one step."""

    def __post_init__(self) -> None:
        _check_params(self)

    @property
    def eta(self) -> float:
        return eta_for_unit_force(self.rho_unit, self.rho0)


def obstacle_repulsion(
    view: PursuerView, arena_radius: float, p: RepulsionParams
) -> tuple[np.ndarray, float]:
    """Summed repulsion from the LiDAR obstacle points and the wall, and the minimum clearance."""
    clear_w, away_w = wall_clearance(view.pos, arena_radius, p.body_radius)
    if len(view.obstacles):
        delta = view.pos[None] - view.obstacles
        dist = np.linalg.norm(delta, axis=-1)
        clear = np.concatenate([[clear_w], dist - p.body_radius])
        away = np.vstack([away_w[None], delta / np.maximum(dist, 1e-9)[:, None]])
    else:
        clear, away = np.array([clear_w]), away_w[None]
    return repulsion(clear, away, p.eta, p.rho0), float(clear.min())


class _Heuristic(Controller):
    """Shared loop: per pursuer, a world-frame direction at the speed limit, in the heading frame."""

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        self._last = np.zeros((config.num_pursuers, 2))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self._commands(pursuer_views(obs, self.config, self.params.repulsion.min_width))

    def _commands(self, views: list[PursuerView]) -> np.ndarray:
        """Each pursuer's :meth:`velocity`, limited to the speed limit, in its heading frame."""
        cfg = self.config
        out = np.zeros((len(views), 2))
        for i, view in enumerate(views):
            if view.evader_pos is None:  # nothing to chase yet: keep the last command
                out[i] = self._last[i]
                continue
            v_world = self.velocity(i, view)
            speed = np.linalg.norm(v_world)
            if speed > cfg.pursuer_max_speed:
                v_world = v_world * cfg.pursuer_max_speed / speed
            out[i] = world_to_heading(v_world, view.yaw)
        self._last = out
        return out

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class APFParams:
    """Khatib-style APF pursuer (docs/baselines.md, "APF pursuer")."""

    spacing_radius: float = 6.0
    """d_s: teammates within it interact, m."""
    spacing_offset: float = 0.8
    """offset of the spacing law, m."""
    spacing_lambda: float = 1.0
    """lambda of the spacing law; its zero is at offset + 2 lambda = 2.8 m (the spacing d* ~ 2.8 m)."""
    repulsion: RepulsionParams = field(default_factory=RepulsionParams)

    def __post_init__(self) -> None:
        _check_params(self)


class APFPursuer(_Heuristic):
    """F = F_att + F_rep + F_in at the speed limit; tangent escape from local minima."""

    name = "apf"

    def __init__(self, params: APFParams | None = None) -> None:
        self.params = params or APFParams()

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        self._heading = np.tile([1.0, 0.0], (config.num_pursuers, 1))

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        p = self.params
        f_att = unit(view.evader_pos - view.pos)
        f_rep, _ = obstacle_repulsion(view, self.config.arena.radius, p.repulsion)
        f_in = np.zeros(2)
        if len(view.mates_pos):
            rel = view.mates_pos - view.pos
            d = np.linalg.norm(rel, axis=-1)
            near = d < p.spacing_radius
            if near.any():
                gain = 0.5 - p.spacing_lambda / np.maximum(d[near] - p.spacing_offset, 0.05)
                f_in = (unit(rel[near]) * gain[:, None]).mean(axis=0)
        f = f_att + f_rep + f_in
        if np.dot(f_att, f_att + f_rep) < 0:  # attraction cancelled by an obstacle or the wall
            ref = f_in if np.linalg.norm(f_in) > 0.3 else self._heading[i]
            f = tangent(f_rep, ref)
        if np.linalg.norm(view.vel) > 0.2:
            self._heading[i] = unit(view.vel)
        return self.config.pursuer_max_speed * unit(f)


@dataclass(frozen=True)
class AngelaniParams:
    """Angelani's collective predation, holonomic reading (docs/baselines.md)."""

    r_rep: float = 6.0
    """Teammates within it repel, m (scaled suggestion ~6 m)."""
    r0: float = 1.0
    """Midpoint of the sigmoid repulsion, m (scaled suggestion 1.0 m)."""
    sigma: float = 0.15
    """Width of the sigmoid, m."""
    repulsion: RepulsionParams = field(default_factory=RepulsionParams)

    def __post_init__(self) -> None:
        _check_params(self)


class AngelaniPursuer(_Heuristic):
    """d_i = u(F_rep) + u(F_align) + u(F_att) (+ obstacle / wall repulsion), at the speed limit."""

    name = "angelani"

    def __init__(self, params: AngelaniParams | None = None) -> None:
        self.params = params or AngelaniParams()

    def reset(self, config: TaskConfig) -> None:
        super().reset(config)
        self._prev: np.ndarray | None = None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        # F_align sums every pursuer's recent displacement; each pursuer knows the team's
        # positions through the link, so use its own view of them (row i of teammate_est).
        est = np.asarray(obs["teammate_est"], dtype=np.float64)[..., :2]
        self._align = np.nan_to_num((est - self._prev).sum(axis=1)) if self._prev is not None else None
        self._prev = est
        return super().act(obs)

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        p = self.params
        f_att = view.evader_pos - view.pos
        f_rep_team = np.zeros(2)
        if len(view.mates_pos):
            rel = view.mates_pos - view.pos
            d = np.linalg.norm(rel, axis=-1)
            near = d < p.r_rep
            w = 1.0 / (1.0 + np.exp((d[near] - p.r0) / p.sigma))
            f_rep_team = -(unit(rel[near]) * w[:, None]).sum(axis=0)
        f_align = self._align[i] if self._align is not None else np.zeros(2)
        f_obs, _ = obstacle_repulsion(view, self.config.arena.radius, p.repulsion)
        d = unit(f_rep_team) + unit(f_align) + unit(f_att) + f_obs
        return self.config.pursuer_max_speed * unit(d)


@dataclass(frozen=True)
class JanosovParams:
    """Janosov et al.'s group chasing with prediction (docs/baselines.md)."""

    tau_max: float = 5.0
    """Prediction horizon cap, s."""
    c_v: float = 0.01
    """Chase friction, m s. Sign: damping, (v_e - v_i), which slows the chaser when it closes
    faster than the evader retreats; the public code's (v_i - v_e) amplifies relative velocity
    (tests/policies compare both)."""
    c_inter: float = 0.5
    """Weight of the inter-chaser term."""
    r_inter: float = 5.0
    """Inter-chaser repulsion radius, m."""
    c_f: float = 0.01
    """Inter-chaser friction, m s (damping sign as c_v)."""
    wall_start: float = 1.5
    """The wall ramp starts this far inside the wall (R_a = R - wall_start), m."""
    wall_width: float = 1.2
    """r_wall of the sinusoidal ramp, m."""
    damping_sign: float = 1.0
    """+1: damping friction (default); -1: the public code's amplifying sign."""
    repulsion: RepulsionParams = field(default_factory=RepulsionParams)

    def __post_init__(self) -> None:
        _check_params(self)


class JanosovPursuer(_Heuristic):
    """v_i = v_chase + v_inter + v_wall + obstacle repulsion, limited to the speed limit."""

    name = "janosov"

    def __init__(self, params: JanosovParams | None = None) -> None:
        self.params = params or JanosovParams()

    def velocity(self, i: int, view: PursuerView) -> np.ndarray:
        p, cfg = self.params, self.config
        v_p = cfg.pursuer_max_speed
        to_e = view.evader_pos - view.pos
        d_ie = max(float(np.linalg.norm(to_e)), 1e-3)
        tau = np.clip(d_ie / v_p, 0.0, p.tau_max)
        x_hat = view.evader_pos + unit(view.evader_vel) * v_p * tau
        friction = p.damping_sign * (view.evader_vel - view.vel) / d_ie**2
        v_chase = v_p * unit(unit(x_hat - view.pos) + p.c_v * friction)

        v_inter = np.zeros(2)
        if len(view.mates_pos):
            rel = view.pos[None] - view.mates_pos
            d = np.maximum(np.linalg.norm(rel, axis=-1), 1e-3)
            near = d < p.r_inter
            if near.any():  # the friction alone would otherwise become a full unit push
                push = unit(rel[near]) * ((p.r_inter - d[near]) / d[near])[:, None]
                fric = p.damping_sign * (view.mates_vel[near] - view.vel[None]) / (d[near] ** 2)[:, None]
                v_inter = p.c_inter * v_p * unit((push + p.c_f * fric).sum(axis=0))

        r = float(np.linalg.norm(view.pos))
        r_a = cfg.arena.radius - p.wall_start
        if r < r_a:
            s = 0.0
        elif r > r_a + p.wall_width:
            s = 1.0
        else:
            s = 0.5 * np.sin(np.pi * (r - r_a) / p.wall_width - np.pi / 2) + 0.5
        v_wall = -s * v_p * view.pos / max(r, 1e-9)
        f_obs, _ = obstacle_repulsion(view, np.inf, p.repulsion)  # the ramp handles the wall
        return v_chase + v_inter + v_wall + v_p * f_obs


class HoverController(Controller):
    """Zero velocity for every pursuer: the team holds position (a reference and a test tool)."""

    name = "hover"

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.zeros((np.asarray(obs["proprio"]).shape[0], 2))


HEURISTICS: dict[str, type[Controller]] = {
    "apf": APFPursuer,
    "angelani": AngelaniPursuer,
    "janosov": JanosovPursuer,
    "hover": HoverController,
}
PARAMS: dict[str, type] = {"apf": APFParams, "angelani": AngelaniParams, "janosov": JanosovParams}
"""The heuristics that take parameters, and their parameter dataclasses."""
TUNED_NAME = "tuned"
"""``NAME@tuned``: the parameters shipped in ``psto_mj/data/heuristics_tuned.json``."""
TUNED_FILE = "heuristics_tuned.json"
TUNED_FORMAT = 1


def flat_params(params: Any) -> dict[str, float]:
    """A parameter dataclass as ``{"field": value, "repulsion.rho0": value, ...}``."""
    out: dict[str, float] = {}
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            out.update({f"{f.name}.{k}": v for k, v in flat_params(value).items()})
        else:
            out[f.name] = float(value)
    return out


def params_from_flat(name: str, values: dict[str, Any]) -> Any:
    """The parameters of heuristic ``name``: its defaults with ``values`` (dotted keys, as
    :func:`flat_params` writes them) put in. Unknown keys and non-numbers are errors that list
    the parameters there are."""
    if name not in PARAMS:
        raise ValueError(
            f"heuristic {name!r} takes no parameters; parameterised: {', '.join(sorted(PARAMS))}"
        )
    default = PARAMS[name]()
    allowed = flat_params(default)
    checked: dict[str, float] = {}
    for key, value in values.items():
        if key not in allowed:
            raise ValueError(f"{name} has no parameter {key!r}; its parameters: {', '.join(allowed)}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise ValueError(f"{name} parameter {key} must be a finite number, got {value!r}")
        checked[key] = float(value)
    return _with_flat(default, checked)


def _with_flat(params: Any, values: dict[str, float]) -> Any:
    """``params`` with the dotted ``values`` put in, nested dataclasses at any depth."""
    nested: dict[str, dict[str, float]] = {}
    top: dict[str, Any] = {}
    for key, value in values.items():
        outer, _, inner = key.partition(".")
        if inner:
            nested.setdefault(outer, {})[inner] = value
        else:
            top[key] = int(value) if isinstance(getattr(params, key), int) else value
    for outer, fields in nested.items():
        top[outer] = _with_flat(getattr(params, outer), fields)
    return dataclasses.replace(params, **top)


def tuned_params(name: str, source: str | Path = TUNED_NAME) -> dict[str, float]:
    """Heuristic ``name``'s tuned parameters from a file of ``python -m psto_mj.evaluation.tune``
    (``tuned``: the shipped one)."""
    path = (
        Path(str(resources.files("psto_mj") / "data" / TUNED_FILE))
        if str(source) == TUNED_NAME
        else Path(source)
    )
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"tuned heuristic parameters at {path} are unreadable ({e})") from e
    if not isinstance(data, dict) or data.get("format") != TUNED_FORMAT:
        raise ValueError(f"{path} is not a tuned-parameter file of python -m psto_mj.evaluation.tune")
    entry = data.get("controllers", {}).get(name)
    if entry is None:
        raise ValueError(
            f"{path} has no tuned parameters for {name}; it has {', '.join(data.get('controllers', {}))}"
        )
    return dict(entry["params"])


def split_spec(spec: str) -> tuple[str, str, str]:
    """``(name, kind, source)`` of a heuristic spec: the lower-case name; kind ``""`` (defaults,
    ``apf``), ``"json"`` (``apf@{...}``), ``"tuned"`` (``apf@tuned``) or ``"file"``
    (``apf@FILE.json``); source is what follows the ``@``."""
    name, sep, source = spec.partition("@")
    if not sep:
        kind = ""
    elif source.lstrip().startswith("{"):
        kind = "json"
    else:
        kind = "tuned" if source == TUNED_NAME else "file"
    return name.lower(), kind, source


def make_heuristic(spec: str) -> Controller:
    """A heuristic by name, with its defaults (``apf``), parameters as JSON (``apf@{"spacing_radius": 5}``)
    or from a tuning file (``apf@tuned``, ``apf@FILE.json``)."""
    name, kind, source = split_spec(spec)
    if name not in HEURISTICS:
        raise ValueError(f"unknown heuristic {name!r}; choose one of {', '.join(sorted(HEURISTICS))}")
    if not kind:
        return HEURISTICS[name]()
    if kind == "json":
        try:
            values = json.loads(source)
        except json.JSONDecodeError as e:
            raise ValueError(f"{spec!r}: the parameters after @ are not valid JSON ({e})") from e
    else:
        values = tuned_params(name, source)
    controller = HEURISTICS[name](params_from_flat(name, values))  # type: ignore[call-arg]
    controller.name = spec if kind == "json" else f"{name}@{source}"
    return controller


def is_heuristic(spec: str) -> bool:
    """Whether ``spec`` names a heuristic (with or without ``@`` parameters)."""
    return split_spec(spec)[0] in HEURISTICS


# The pincer builds on the shared loop and repulsion above, so it registers after them (the
# package's __init__ imports this module first, whichever heuristic is asked for).
from psto_mj.policies.pincer import PincerParams, PincerPursuer  # noqa: E402

HEURISTICS["pincer"] = PincerPursuer
PARAMS["pincer"] = PincerParams

from psto_mj.policies.lookahead import LookaheadParams, LookaheadPincer  # noqa: E402

HEURISTICS["lookahead"] = LookaheadPincer
PARAMS["lookahead"] = LookaheadParams


__all__ = [
    "HEURISTICS",
    "PARAMS",
    "APFPursuer",
    "AngelaniPursuer",
    "HoverController",
    "JanosovPursuer",
    "LookaheadPincer",
    "PincerPursuer",
    "flat_params",
    "is_heuristic",
    "make_heuristic",
    "params_from_flat",
    "split_spec",
    "tuned_params",
]
