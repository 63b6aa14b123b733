"""Typed, validated configuration of the pursuit task (one default per field, documented).

``TaskConfig`` nests the arena, rewards, evader, domain randomisation and controller
settings. :func:`apply_overrides` builds a new config from keyword overrides, nested as
dicts or dotted names (``{"reward": {"w_time": 0.1}}`` or ``{"reward.w_time": 0.1}``), and
names the valid keys when one is unknown.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from psto_mj.comms import LinkConfig, TrackerConfig
from psto_mj.control.controllers import ControllerConfig
from psto_mj.control.guard import GuardConfig
from psto_mj.perception.psto import PSTOConfig
from psto_mj.tasks.lidar import LidarConfig
from psto_mj.validation import (
    check_bool,
    check_choice,
    check_int,
    check_interval,
    check_positive,
    check_real,
    check_vector,
    fail,
)

MAX_PURSUERS = 4
MAX_OBSTACLES = 9
EVADER_SPEED_RANGE = (0.0, 2.5)
PREDICTORS = ("lstm", "cv")
FORMATIONS = ("pursuer", "evader")
OUTCOMES = ("running", "capture", "collision", "escape", "timeout", "error")


@dataclass(frozen=True)
class ArenaConfig:
    """Circular arena with a wall of box segments and box obstacles."""

    radius: float = 9.0
    """Inner radius of the boundary wall, m (the paper's 9.0 m)."""
    wall_segments: int = 64
    """Boundary polygon segments; 64 keeps the wall within 11 mm of the circle."""
    wall_height: float = 3.0
    """m; well above the LiDAR's +20 degree ray at 10 m only near the wall, which is what matters."""
    obstacle_size: float = 0.4
    """Side of the square box obstacles, m (the paper's 0.4 x 0.4 m)."""
    obstacle_height: float = 2.5
    """m."""
    obstacle_gap: float = 1.0
    """Minimum free gap between two obstacles, m (so a drone fits between them)."""
    wall_clearance: float = 0.8
    """Minimum distance from an obstacle centre to the wall, m."""
    spawn_clearance: float = 1.5
    """Minimum distance from an obstacle centre to any spawn position, m."""
    evader_spawn_margin: float = 1.5
    """The evader spawns at least this far inside the wall, m."""

    def __post_init__(self) -> None:
        check_positive(
            "ArenaConfig",
            ("radius", self.radius),
            ("wall_height", self.wall_height),
            ("obstacle_size", self.obstacle_size),
            ("obstacle_height", self.obstacle_height),
        )
        check_int("ArenaConfig", "wall_segments", self.wall_segments, 8, 512)
        for name in ("obstacle_gap", "wall_clearance", "spawn_clearance", "evader_spawn_margin"):
            check_real("ArenaConfig", name, getattr(self, name), 0.0, self.radius)


@dataclass(frozen=True)
class RewardConfig:
    """Weights and parameters of the paper's reward (Sec. III-C-3); every term is configurable."""

    w_pursuit: float = 0.05
    """Weight of r_purs = mean + min closing speed, (m/s). Its sum over an episode telescopes to
    the distance closed. Kept small: against a faster evader, chasing makes it flee (negative
    closing speed) while hovering lets it wander, so a large weight pays for not engaging."""
    w_coord: float = 0.02
    """Weight of r_coord = exp(-(d_mean - d_des)^2 / 2 sigma^2), in [0, 1]."""
    w_form: float = 0.02
    """Weight of r_form = mean angle (rad) between closest-teammate and evader directions, in [0, pi]."""
    formation: str = "pursuer"
    """Where r_form's angle is measured. ``pursuer``: the paper's formula, between the directions
    from pursuer i to its closest teammate and to the evader. That angle is pi/2 for two pursuers
    side by side, pi for one behind the other and 0 for two flanking the evader, so it pays for
    trailing rather than for the encirclement it is meant to promote. ``evader``: the angle at
    the evader between i and its closest teammate (pi when they flank it, 0 side by side)."""
    w_safety: float = 0.5
    """Weight of r_obs = mean log(min(1, d_min / d_safety)) (<= 0)."""
    w_time: float = 0.1
    """Weight of r_time = -1 per step. Larger than w_coord + pi w_form, so that no positive
    per-step term makes waiting pay: capturing sooner is always worth more."""
    d_des: float = 3.0
    """Desired mean inter-pursuer distance, m."""
    sigma_coord: float = 1.5
    """Bandwidth of the coordination Gaussian, m."""
    d_safety: float = 1.0
    """Range under which the safety barrier is active, m."""
    capture: float = 30.0
    """Sparse reward on capture."""
    collision: float = -20.0
    """Sparse reward on a pursuer collision."""
    escape: float = -10.0
    """Sparse reward when the evader leaves the arena."""
    timeout: float = -5.0
    """Sparse reward at the time limit."""

    def __post_init__(self) -> None:
        check_positive(
            "RewardConfig",
            ("d_des", self.d_des),
            ("sigma_coord", self.sigma_coord),
            ("d_safety", self.d_safety),
        )
        check_choice("RewardConfig", "formation", self.formation, FORMATIONS)
        for f in dataclasses.fields(self):
            if f.name != "formation":
                check_real("RewardConfig", f.name, getattr(self, f.name))


@dataclass(frozen=True)
class EvaderConfig:
    """Multi-modal APF evader with tangential fields (docs/baselines.md, scaled to the arena)."""

    sense_radius: float = 6.0
    """r_s: pursuers within this distance repel, m."""
    slip_radius: float = 3.5
    """r_slip: two pursuers within it trigger the slip-between check, m."""
    rho0: float = 2.0
    """Influence distance of obstacle and wall repulsion, m."""
    rho_unit: float = 0.5
    """Clearance at which the repulsion has unit magnitude (sets eta), m."""
    body_radius: float = 0.32
    """Clearance is measured from this radius around the evader's centre, m."""
    switch_distance: float = 2.8
    """A pursuer this close lets the evader switch its wall-following side, m."""
    panic_wander: float = 0.2
    """Below this panic level the evader wanders (zigzag)."""
    wander_hold: tuple[float, float] = (1.0, 1.4)
    """Hold time of a wander heading, s (uniform in the interval)."""
    wall_guard: float = 0.6
    """Clearance under which repulsion is added back while sliding along a wall, m."""
    brake: bool = False
    """Collision prevention on the evader's own commands (the margin and time constant of
    ``TaskConfig.guard``). Without it the evader's repulsion brakes too late at 2.0 m/s, and it
    flies out of the arena (an ``escape``) in a fifth to a half of the episodes; off by default so
    the tables measured before it keep their meaning."""

    def __post_init__(self) -> None:
        check_bool("EvaderConfig", "brake", self.brake)
        check_positive(
            "EvaderConfig",
            ("sense_radius", self.sense_radius),
            ("slip_radius", self.slip_radius),
            ("rho0", self.rho0),
            ("rho_unit", self.rho_unit),
            ("body_radius", self.body_radius),
            ("switch_distance", self.switch_distance),
        )
        if not self.rho_unit < self.rho0:
            fail("EvaderConfig", "rho_unit", f"< rho0 ({self.rho0})", self.rho_unit)
        check_real("EvaderConfig", "panic_wander", self.panic_wander, 0.0, 1.0)
        check_interval("EvaderConfig", "wander_hold", self.wander_hold)


@dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomisation, sampled per episode and per drone (on in training, off by default here).

    Scale intervals multiply the nominal value; the controller keeps the nominal model.
    """

    enabled: bool = False
    mass_scale: tuple[float, float] = (0.9, 1.1)
    inertia_scale: tuple[float, float] = (0.85, 1.15)
    motor_tau: tuple[float, float] = (0.02, 0.045)
    """Motor time constant, s (nominal 0.03)."""
    thrust_scale: tuple[float, float] = (0.92, 1.08)
    """Thrust coefficient (actuator gain)."""
    drag_scale: tuple[float, float] = (0.6, 1.5)
    proprio_noise: tuple[float, float, float] = (0.005, 0.03, 0.03)
    """Gaussian std on the proprioceptive attitude quaternion (then renormalised), body
    velocity (m/s) and body rate (rad/s)."""
    relative_noise: tuple[float, float] = (0.05, 0.05)
    """Gaussian std on shared positions (m) and velocities (m/s) of teammates and evader."""

    def __post_init__(self) -> None:
        for name in ("mass_scale", "inertia_scale", "motor_tau", "thrust_scale", "drag_scale"):
            check_interval(
                "RandomizationConfig", name, getattr(self, name), lo=1e-6 if name != "drag_scale" else 0
            )
        check_vector("RandomizationConfig", "proprio_noise", self.proprio_noise, 3, nonnegative=True)
        check_vector("RandomizationConfig", "relative_noise", self.relative_noise, 2, nonnegative=True)


@dataclass(frozen=True)
class TaskConfig:
    """The pursuit task: team, obstacles, evader, timing, and the nested parts."""

    num_pursuers: int = 2
    """Pursuers in the team, 1..4 (1 is the paper's 1-vs-1 ablation)."""
    num_obstacles: int = 3
    """Box obstacles per episode, 0..9."""
    evader_speed: float = 1.0
    """m/s, 0..2.5 (the paper evaluates 0.8..2.0)."""
    pursuer_max_speed: float = 0.8
    """Pursuer speed limit, m/s (the paper's v_max)."""
    full_speed: bool = False
    """Fly every pursuer command at the speed limit in its direction (what a ``+full``
    controller flies) instead of clipping it there: lets PPO fine-tune a student that is flown so."""
    capture_radius: float = 1.4
    """Capture when any pursuer is closer than this to the evader, m."""
    flight_altitude: float = 1.0
    """Altitude hold setpoint of everyone, m."""
    spawn_distance: float = 3.5
    """The team spawns this far behind (-x of) the evader, m."""
    spawn_spread: float = 1.6
    """Lateral spacing of the spawned pursuers, m."""
    episode_steps: int = 300
    """Time limit in policy steps (300 x 0.1 s = the paper's 30 s)."""
    control_dt: float = 0.1
    """Policy period, s (10 Hz)."""
    physics_dt: float = 0.005
    """Physics and flight-controller period, s (200 Hz; see README, "Physics timestep")."""
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    evader: EvaderConfig = field(default_factory=EvaderConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    """Collision prevention on the pursuers' commands (:mod:`psto_mj.control.guard`); off by default."""
    lidar: LidarConfig = field(default_factory=LidarConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    psto: PSTOConfig = field(default_factory=PSTOConfig)
    perception: bool = True
    """Off: no LiDAR, link or PSTO (zeros); teammate and evader estimates are the true states.
    For flight-dynamics studies and the physics benchmark."""
    predictor: str = "lstm"
    """Evader predictor: ``lstm`` (trained weights shipped with the package) or ``cv``
    (constant-velocity extrapolation of the Kalman estimate)."""

    def __post_init__(self) -> None:
        o = "TaskConfig"
        check_int(o, "num_pursuers", self.num_pursuers, 1, MAX_PURSUERS)
        check_int(o, "num_obstacles", self.num_obstacles, 0, MAX_OBSTACLES)
        check_real(o, "evader_speed", self.evader_speed, *EVADER_SPEED_RANGE)
        check_real(o, "pursuer_max_speed", self.pursuer_max_speed, 0.05, 3.0)
        check_real(o, "capture_radius", self.capture_radius, 0.3, self.arena.radius)
        check_real(o, "flight_altitude", self.flight_altitude, 0.3, 2.5)
        check_real(o, "spawn_distance", self.spawn_distance, 0.0, self.arena.radius)
        check_real(o, "spawn_spread", self.spawn_spread, 0.7, 4.0)
        check_int(o, "episode_steps", self.episode_steps, 1, 100_000)
        check_choice(o, "predictor", self.predictor, PREDICTORS)
        check_bool(o, "perception", self.perception)
        check_bool(o, "full_speed", self.full_speed)
        check_positive(o, ("control_dt", self.control_dt), ("physics_dt", self.physics_dt))
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            fail(o, "control_dt", f"an integer multiple of physics_dt ({self.physics_dt})", self.control_dt)
        if self.physics_dt > 0.01:
            fail(o, "physics_dt", "<= 0.01 s for a stable attitude loop", self.physics_dt)
        if abs(self.psto.step_dt - self.control_dt) > 1e-9:
            # Prediction steps are policy steps.
            fail(o, "psto.step_dt", f"equal to control_dt ({self.control_dt})", self.psto.step_dt)
        if (
            self.num_pursuers > 1
            and self.spawn_spread * (self.num_pursuers - 1) / 2 > self.arena.radius - 1.0
        ):
            fail(o, "spawn_spread", f"small enough for {self.num_pursuers} pursuers", self.spawn_spread)

    @property
    def substeps(self) -> int:
        """Physics steps per policy step."""
        return int(round(self.control_dt / self.physics_dt))


def apply_overrides(cfg: Any, overrides: dict[str, Any]) -> Any:
    """A copy of dataclass ``cfg`` with ``overrides`` applied (nested dicts or dotted names)."""
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if rest:
            nested.setdefault(head, {})
            if not isinstance(nested[head], dict):
                raise ValueError(f"override {key!r} conflicts with {head!r}")
            nested[head][rest] = value
        elif isinstance(value, dict):
            nested.setdefault(head, {}).update(value)
        else:
            nested[head] = value
    names = {f.name: f for f in dataclasses.fields(cfg)}
    changes: dict[str, Any] = {}
    for key, value in nested.items():
        if key not in names:
            raise ValueError(
                f"unknown {type(cfg).__name__} option {key!r}; valid options: {', '.join(sorted(names))}"
            )
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = apply_overrides(current, value)
        else:
            if isinstance(current, tuple) and isinstance(value, list):
                value = tuple(value)
            changes[key] = value
    return dataclasses.replace(cfg, **changes)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a config (for saving next to checkpoints and results)."""
    return dataclasses.asdict(cfg)
