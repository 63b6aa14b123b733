"""What every pursuer controller sees and returns, and helpers to read it from an observation.

A controller takes the composer observation dict of one world and returns the env action:
(N, 2) body-frame planar velocity commands in m/s. Heuristics read only what a pursuer has on
board: its own state estimate, teammates and evader as received over the radio link
(``teammate_est``, ``evader_est``) and its LiDAR, through the PSTO's LiDAR channel. In a world
with perception off (``TaskConfig.perception=False``: exact states, no LiDAR) they see the
obstacles as the nearest points of the true boxes instead, within LiDAR range.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from psto_mj.geometry import yaw_from_quat
from psto_mj.perception.psto import PSTOConfig
from psto_mj.tasks.config import TaskConfig
from psto_mj.tasks.kernels import GLOBAL_STATE_SLICES

RUNTIMES = ("torch", "onnx")
"""What a learned controller acts through: torch, or ONNX Runtime (one thread; about 4x faster a
call at batch 1 on a CPU, and what a drone runs)."""


def check_runtime(runtime: str) -> None:
    """Raise ``ValueError`` unless ``runtime`` is one of :data:`RUNTIMES`."""
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")


GROUP_KEYS = {"psto": "psto", "proprio": "proprio", "critic": "global_state", "intent": "intent"}
"""Observation groups (training's names, what a learned actor reads) -> the task's observation
keys: the critic's group is ``global_state``."""
DRONE_MASK_RADIUS = 0.6
"""LiDAR returns this close to a teammate's or the evader's estimate are that drone, m."""
CLUSTER_BREAK = 0.5
"""Adjacent LiDAR columns whose ranges differ by more than this belong to different obstacles, m."""


class Controller:
    """Base class of pursuer controllers; subclasses implement :meth:`act`."""

    name = "controller"
    task_overrides: dict = {}  # noqa: RUF012 (read only)
    """TaskConfig overrides the controller must be evaluated with (e.g. one pursuer)."""

    def reset(self, config: TaskConfig) -> None:
        """Start an episode of a task with ``config`` (team size, speed limit, arena)."""
        self.config = config

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Body-frame velocity commands (N, 2), m/s, for one world's observation dict."""
        raise NotImplementedError


class PolicyWrapper(Controller):
    """A controller built on a learned policy, :attr:`lead`, that perceives and flies as it does:
    what the evaluation and a log replay read of a policy (its PSTO grid, kind, observation groups,
    metadata, speed limit) and how an actor's output becomes a command (``full_speed``,
    ``command``, ``flown``) are the lead's."""

    lead: Any

    psto = property(lambda self: self.lead.psto)
    kind = property(lambda self: self.lead.kind)
    obs_groups = property(lambda self: self.lead.obs_groups)
    meta = property(lambda self: self.lead.meta)
    max_speed = property(lambda self: self.lead.max_speed)
    full_speed = property(lambda self: self.lead.full_speed)
    command = property(lambda self: self.lead.command)
    flown = property(lambda self: self.lead.flown)


def controller_task(own: dict[str, Any], user: dict[str, Any]) -> dict[str, Any]:
    """The TaskConfig overrides of a controller's worlds: its ``own`` (its task_overrides), then
    the ``user``'s on top, so ``--override guard.time_constant=0.5`` changes the guard a policy
    flies behind instead of being replaced by it. A section given whole on both sides
    (``guard={...}``) is merged field by field."""
    out = dict(own)
    for key, value in user.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            value = controller_task(out[key], value)
        out[key] = value
    return out


def flight_task(controller: Controller, user: dict[str, Any] | None = None) -> dict[str, Any]:
    """The TaskConfig overrides ``controller`` flies with: the PSTO grid a learned policy was
    trained with (where it is not the default), its ``task_overrides`` (the collision guard a
    policy flies behind, the 1-vs-1 ablation's one pursuer), and ``user``'s on top
    (:func:`controller_task`)."""
    psto = getattr(controller, "psto", None)
    own = {"psto": asdict(psto)} if isinstance(psto, PSTOConfig) and psto != TaskConfig().psto else {}
    own.update(controller.task_overrides)
    return controller_task(own, user or {})


def flight_config(task: dict[str, Any], team: int, obstacles: int, speed: float) -> TaskConfig:
    """The TaskConfig of a cell (``team`` pursuers, ``obstacles``, evader ``speed``) flown with the
    overrides ``task`` (:func:`flight_task`); a controller's own ``num_pursuers`` (the 1-vs-1
    ablation flies one) replaces ``team``."""
    from psto_mj.tasks import make_config

    task = dict(task)
    return make_config(task.pop("num_pursuers", team), obstacles, speed, **task)


@dataclass
class PursuerView:
    """One pursuer's on-board information, in world-frame planar coordinates."""

    pos: np.ndarray
    vel: np.ndarray
    yaw: float
    mates_pos: np.ndarray
    mates_vel: np.ndarray
    evader_pos: np.ndarray | None
    evader_vel: np.ndarray | None
    obstacles: np.ndarray
    """Nearest point of each LiDAR obstacle cluster (K, 2), wall and drones removed (perception
    off: of each true obstacle box within LiDAR range)."""


def pursuer_views(obs: dict[str, np.ndarray], config: TaskConfig, min_width: int = 1) -> list[PursuerView]:
    """Unpack an observation into one :class:`PursuerView` per pursuer (``min_width``: see
    :func:`lidar_obstacles`)."""
    est = np.asarray(obs["teammate_est"], dtype=np.float64)
    ev = np.asarray(obs["evader_est"], dtype=np.float64)
    quat = np.asarray(obs["proprio"], dtype=np.float64)[:, :4]
    psto = np.asarray(obs["psto"])
    boxes = None if config.perception else obstacle_centres(obs["global_state"], config.arena.radius)
    n = est.shape[0]
    views = []
    for i in range(n):
        own = est[i, i]
        mates = np.array([est[i, j] for j in range(n) if j != i]).reshape(-1, 6)
        mates = mates[np.isfinite(mates).all(axis=1)]
        seen = bool(ev[i, 6] > 0.5) and np.isfinite(ev[i, :6]).all()
        yaw = float(yaw_from_quat(quat[i]))
        drones = [mates[:, :2]]
        if seen:
            drones.append(ev[i, None, :2])
        views.append(
            PursuerView(
                pos=own[:2].copy(),
                vel=own[3:5].copy(),
                yaw=yaw,
                mates_pos=mates[:, :2],
                mates_vel=mates[:, 3:5],
                evader_pos=ev[i, :2].copy() if seen else None,
                evader_vel=ev[i, 3:5].copy() if seen else None,
                obstacles=lidar_obstacles(
                    psto[i, 0],
                    config.psto,
                    own[:2],
                    yaw,
                    np.vstack(drones),
                    config.arena.radius,
                    min_width=min_width,
                )
                if boxes is None
                else box_points(boxes, own[:2], config.arena.obstacle_size / 2, config.lidar.r_max),
            )
        )
    return views


def obstacle_centres(global_state: np.ndarray, arena_radius: float) -> np.ndarray:
    """World-frame centres (K, 2) of the obstacle boxes, from any agent's ``global_state`` row
    (its own position and its obstacle slots, relative to it and a mask, are in arena radii)."""
    row = np.asarray(global_state, dtype=np.float64)[0]
    s = GLOBAL_STATE_SLICES
    slots = row[s["obstacles"]].reshape(-1, 3)
    own = row[s["own"]][:2]
    return (slots[slots[:, 2] > 0.5, :2] + own) * arena_radius


def box_points(centres: np.ndarray, pos: np.ndarray, half: float, r_max: float) -> np.ndarray:
    """The nearest point (K, 2) of each axis-aligned square box (centre, half side ``half``) to
    ``pos``, for boxes whose nearest point lies within ``r_max``."""
    if not len(centres):
        return np.zeros((0, 2))
    pts = np.clip(pos[None, :], centres - half, centres + half)
    return pts[np.linalg.norm(pts - pos[None, :], axis=1) <= r_max]


def lidar_obstacles(
    lidar_channel: np.ndarray,
    cfg: PSTOConfig,
    pos: np.ndarray,
    yaw: float,
    drones: np.ndarray,
    arena_radius: float,
    min_row: int = 1,
    min_width: int = 1,
) -> np.ndarray:
    """Obstacle points (K, 2) in the world from a PSTO LiDAR channel (rows, cols).

    Per azimuth column, the nearest return over rows ``min_row`` and up (row 0 looks at the
    floor); returns near known drones or at the boundary wall are removed (the wall is known
    and handled on its own); contiguous columns at similar range form one obstacle, which
    contributes its nearest point, so a wide obstacle does not push harder than a narrow one.
    Clusters of fewer than ``min_width`` columns are dropped (a lone spurious return).
    """
    ch = np.asarray(lidar_channel, dtype=np.float64)[min_row:]
    prox = ch.max(axis=0)
    cols = np.flatnonzero(prox > 0)
    if len(cols) == 0:
        return np.zeros((0, 2))
    r = cfg.r_max - prox[cols]
    az = cfg.azim_centers_rad[cols] + yaw
    pts = pos[None, :] + r[:, None] * np.stack([np.cos(az), np.sin(az)], axis=-1)
    keep = np.linalg.norm(pts, axis=-1) < arena_radius - 0.3
    if len(drones):
        keep &= np.min(np.linalg.norm(pts[:, None, :] - drones[None], axis=-1), axis=1) > DRONE_MASK_RADIUS
    cols, r, pts = cols[keep], r[keep], pts[keep]
    if len(cols) == 0:
        return np.zeros((0, 2))
    # Split into clusters where columns are not adjacent (with wrap-around) or ranges jump.
    breaks = (np.diff(cols) != 1) | (np.abs(np.diff(r)) > CLUSTER_BREAK)
    labels = np.concatenate([[0], np.cumsum(breaks)])
    if len(cols) > 1 and cols[0] == 0 and cols[-1] == cfg.cols - 1 and abs(r[0] - r[-1]) <= CLUSTER_BREAK:
        labels[labels == labels[-1]] = 0
    out = []
    for lab in np.unique(labels):
        idx = np.flatnonzero(labels == lab)
        if len(idx) >= min_width:
            out.append(pts[idx[np.argmin(r[idx])]])
    return np.asarray(out).reshape(-1, 2)


def world_to_heading(v_world: np.ndarray, yaw: float) -> np.ndarray:
    """A world-frame planar vector in the heading frame of a drone with yaw ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1]])
