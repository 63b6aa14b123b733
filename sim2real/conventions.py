"""Odometry and sensor conventions of real logs: twist frames, the LiDAR extrinsic, ``/tf_static``.

* **Twist frame** -- ``nav_msgs/Odometry`` puts the velocity in ``twist.twist.linear``. Swarm-LIO2
  publishes it in the (gravity-aligned) world frame; REP-105 sources (wheel odometry, Nav2, many LIO
  stacks) in ``child_frame_id``, the body. :func:`world_velocity` reads either; :func:`twist_fit`
  compares both readings with the velocity of the differentiated pose, and :func:`twist_warning` says
  when the chosen one does not fit and which one does.
* **Extrinsic** -- :class:`Extrinsic` is the LiDAR's pose in the odometry body frame (rotation and
  translation). The PSTO is built, as in simulation, on the body axes at the LiDAR's origin: a cloud in
  the body frame is shifted by the translation, a cloud in the LiDAR frame is rotated into the body axes.
  :func:`extrinsic_from_tf` reads it from a log's ``/tf_static``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from psto_mj.geometry import quat_mul, quat_to_mat, rpy_quat
from psto_mj.sim2real.logio import FlightLog, LogFormatError, LogWarning, Odometry
from psto_mj.sim2real.schema import TF_STATIC_TOPIC
from psto_mj.validation import check_choice, check_positive, check_vector, fail

__all__ = [
    "CLOUD_FRAMES",
    "TWIST_FRAMES",
    "Extrinsic",
    "ExtrinsicWarning",
    "TwistCheck",
    "TwistConventionWarning",
    "TwistFit",
    "differentiated_velocity",
    "extrinsic_from_tf",
    "static_transforms",
    "twist_fit",
    "twist_warning",
    "world_velocity",
]

TWIST_FRAMES = ("world", "body")
CLOUD_FRAMES = ("body", "lidar")


class TwistConventionWarning(LogWarning):
    """An odometry twist disagrees with the differentiated pose in the convention it is read with."""


class ExtrinsicWarning(LogWarning):
    """The LiDAR extrinsic is a guess (zero for a real log with none given); the text names the flags."""


# ================================================================================================
# The LiDAR extrinsic
# ================================================================================================


@dataclass(frozen=True)
class Extrinsic:
    """The LiDAR's pose in the odometry body frame: ``p_body = R(rotation) p_lidar + translation``."""

    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    """Unit quaternion (w, x, y, z)."""
    source: str = "default"
    """Where it came from (a flag, /tf_static, a profile), for messages and the replay's info."""
    matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_vector("Extrinsic", "translation", self.translation, 3)
        check_vector("Extrinsic", "rotation", self.rotation, 4)
        norm = float(np.linalg.norm(self.rotation))
        if abs(norm - 1.0) > 1e-3:
            fail("Extrinsic", "rotation", "a unit quaternion (w, x, y, z)", self.rotation)
        object.__setattr__(self, "matrix", quat_to_mat(np.asarray(self.rotation) / norm))

    @classmethod
    def from_values(cls, values: Sequence[float], source: str) -> Extrinsic:
        """``X, Y, Z`` (m) or ``X, Y, Z, ROLL, PITCH, YAW`` (m, degrees; ROS roll-pitch-yaw)."""
        vals = [float(v) for v in values]
        if len(vals) not in (3, 6):
            fail("Extrinsic", "values", "3 numbers X,Y,Z or 6 numbers X,Y,Z,ROLL,PITCH,YAW", values)
        rot = rpy_quat(*np.radians(vals[3:])) if len(vals) == 6 else np.array([1.0, 0.0, 0.0, 0.0])
        return cls(tuple(vals[:3]), tuple(float(x) for x in rot), source)  # type: ignore[arg-type]

    @property
    def rotated(self) -> bool:
        return not np.allclose(self.matrix, np.eye(3), atol=1e-12)

    def to_sensor(self, points: np.ndarray, cloud_frame: str) -> np.ndarray:
        """Cloud points (N, 3) float32 -> the PSTO frame (body axes, LiDAR origin), float32."""
        if cloud_frame == "body":  # p_body - t, in float32 as the simulated driver adds it
            t = np.asarray(self.translation, np.float32)
            if points.dtype == np.float32 and points.ndim == 2 and points.shape[1] == 3:
                return _minus(points, t, np.empty_like(points))
            return points - t
        return points @ self.matrix.T.astype(np.float32)  # R p_lidar (+ t - t)

    def as_dict(self) -> dict[str, Any]:
        return {"translation": list(self.translation), "rotation": list(self.rotation), "source": self.source}


@njit(cache=True)
def _minus(points, t, out):  # numba kernel: typed by its first call
    """``points - t`` row by row in float32: numpy's (N, 3) broadcast runs a 3-long inner loop, 3x slower."""
    for i in range(points.shape[0]):
        for j in range(3):
            out[i, j] = points[i, j] - t[j]
    return out


class _Transform(NamedTuple):
    rot: np.ndarray  # (4,) wxyz
    trans: np.ndarray  # (3,)


def static_transforms(log: FlightLog, topic: str = TF_STATIC_TOPIC) -> dict[tuple[str, str], _Transform]:
    """(parent, child) -> transform of every ``/tf_static`` entry (later entries win)."""
    out: dict[tuple[str, str], _Transform] = {}
    if topic not in log.topics:
        return out
    for _, msg in log.messages(topic):
        for tr in msg.transforms:  # type: ignore[attr-defined]
            q, t = tr.transform.rotation, tr.transform.translation
            rot = np.array([q.w, q.x, q.y, q.z], np.float64)
            if not (np.isfinite(rot).all() and abs(np.linalg.norm(rot) - 1.0) <= 1e-3):
                raise LogFormatError(
                    f"{log.path}: {topic}: transform {tr.header.frame_id} -> {tr.child_frame_id} has a "
                    f"rotation {rot.tolist()} that is not a unit quaternion"
                )
            out[(_bare(tr.header.frame_id), _bare(tr.child_frame_id))] = _Transform(
                rot / np.linalg.norm(rot), np.array([t.x, t.y, t.z], np.float64)
            )
    return out


def _bare(frame: str) -> str:
    return frame.lstrip("/")  # ROS 1 frames may carry a leading slash


def _chain(transforms: dict[tuple[str, str], _Transform], start: str, goal: str) -> _Transform | None:
    """Pose of ``goal`` in ``start`` through the tf tree (edges usable both ways), or None."""
    edges: dict[str, list[tuple[str, _Transform]]] = {}
    for (parent, child), tr in transforms.items():
        inv_rot = tr.rot * np.array([1.0, -1.0, -1.0, -1.0])
        edges.setdefault(parent, []).append((child, tr))
        edges.setdefault(child, []).append((parent, _Transform(inv_rot, -(quat_to_mat(inv_rot) @ tr.trans))))
    best = {start: _Transform(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))}
    queue = deque([start])
    while queue:
        frame = queue.popleft()
        here = best[frame]
        for nxt, tr in edges.get(frame, []):
            if nxt not in best:  # compose: pose of nxt in start = here * tr
                best[nxt] = _Transform(
                    quat_mul(here.rot, tr.rot), here.trans + quat_to_mat(here.rot) @ tr.trans
                )
                queue.append(nxt)
    return best.get(goal)


def extrinsic_from_tf(
    log: FlightLog, body_frame: str, cloud_frame_id: str, lidar_frame: str | None = None
) -> tuple[Extrinsic, str]:
    """The LiDAR extrinsic from ``/tf_static`` and the frame the clouds are in (``body`` or ``lidar``).

    The LiDAR frame is ``lidar_frame`` if given, else the clouds' ``frame_id`` when it is not the body
    frame, else the one frame the body has as a child in the tree. Raises LogFormatError naming the
    frames the log has when the transform cannot be found.
    """
    transforms = static_transforms(log)
    body, cloud = _bare(body_frame), _bare(cloud_frame_id)
    frames = sorted({f for pair in transforms for f in pair})
    if not transforms:
        listing = ", ".join(log.topics) or "none"
        raise LogFormatError(
            f"{log.path}: --extrinsics-from-tf: the log has no {TF_STATIC_TOPIC} transforms (topics: "
            f"{listing}); pass --lidar-offset X,Y,Z[,ROLL,PITCH,YAW] instead"
        )
    if lidar_frame is None:
        if cloud and cloud != body:
            lidar_frame = cloud
        else:
            children = sorted({c for (p, c) in transforms if p == body})
            if len(children) != 1:
                raise LogFormatError(
                    f"{log.path}: the clouds are in the body frame {body!r}, which has "
                    f"{len(children)} children in {TF_STATIC_TOPIC} ({', '.join(children) or 'none'}; "
                    f"frames: {', '.join(frames)}); name the LiDAR's with lidar_frame: in a --topics YAML"
                )
            lidar_frame = children[0]
    tr = _chain(transforms, body, _bare(lidar_frame))
    if tr is None:
        raise LogFormatError(
            f"{log.path}: {TF_STATIC_TOPIC} has no chain from the odometry body frame {body!r} to the "
            f"LiDAR frame {lidar_frame!r} (frames: {', '.join(frames)}); name them with body_frame: / "
            f"lidar_frame: in a --topics YAML, or pass --lidar-offset"
        )
    where = "lidar" if cloud == _bare(lidar_frame) else "body"
    ext = Extrinsic(
        tuple(tr.trans.tolist()), tuple(tr.rot.tolist()), f"{TF_STATIC_TOPIC} {body}->{lidar_frame}"
    )  # type: ignore[arg-type]
    return ext, where


# ================================================================================================
# Twist frames and the twist check
# ================================================================================================


def world_velocity(odom: Odometry, twist_frame: str) -> np.ndarray:
    """(T, 3) world-frame velocity from ``twist.linear`` read in ``twist_frame`` (world or body)."""
    check_choice("Odometry", "twist_frame", twist_frame, TWIST_FRAMES)
    if twist_frame == "world":
        return odom.vel
    return np.einsum("tij,tj->ti", quat_to_mat(odom.quat), odom.vel)


def differentiated_velocity(
    t: np.ndarray, pos: np.ndarray, window: float = 0.2, max_span: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Causal velocity of a pose track: ``(p_i - p_j) / (t_i - t_j)`` with ``j`` the last sample at least
    ``window`` s before ``i``. Returns (v (T, 3), j (T,), ok (T,): a pair spanning at most ``max_span``)."""
    j = np.searchsorted(t, t - window, side="right") - 1
    ok = j >= 0
    j = np.maximum(j, 0)
    dt = t - t[j]
    ok &= (dt > 0) & (dt <= max_span)
    v = np.zeros_like(pos)
    v[ok] = (pos[ok] - pos[j[ok]]) / dt[ok, None]
    return v, j, ok


@dataclass(frozen=True)
class TwistCheck:
    """When a twist counts as disagreeing with the differentiated pose."""

    threshold: float = 0.2
    """Median speed error (m/s) above which a reading does not fit."""
    window: float = 0.2
    """Differentiation span, s (long enough that pose noise stays small)."""
    min_samples: int = 10

    def __post_init__(self) -> None:
        check_positive("TwistCheck", ("threshold", self.threshold), ("window", self.window))


class TwistFit(NamedTuple):
    """Median |twist - differentiated pose velocity| for each reading, m/s."""

    world: float
    body: float
    speed: float  # median speed of the differentiated pose, m/s
    twist: float  # median |twist.linear|, m/s
    samples: int


def twist_fit(odom: Odometry, check: TwistCheck = TwistCheck()) -> TwistFit | None:  # noqa: B008 -- frozen
    """How well each twist reading fits the pose, or None with too few samples (or no twist)."""
    if not odom.has_twist or len(odom) < 2:
        return None
    v_d, j, ok = differentiated_velocity(odom.t, odom.pos, check.window)
    if int(ok.sum()) < check.min_samples:
        return None
    i = np.flatnonzero(ok)
    world = 0.5 * (odom.vel[i] + odom.vel[j[i]])  # the twist averaged over the differentiated span
    body_w = world_velocity(odom, "body")
    body = 0.5 * (body_w[i] + body_w[j[i]])
    err = {k: float(np.median(np.linalg.norm(v - v_d[i], axis=1))) for k, v in (("w", world), ("b", body))}
    speed = float(np.median(np.linalg.norm(v_d[i], axis=1)))
    return TwistFit(err["w"], err["b"], speed, float(np.median(np.linalg.norm(odom.vel[i], axis=1))), i.size)


def twist_warning(
    odom: Odometry,
    twist_frame: str,
    why: str,
    check: TwistCheck = TwistCheck(),  # noqa: B008 -- frozen
) -> str | None:
    """A warning text when ``twist_frame`` (chosen because ``why``) does not fit the pose, else None."""
    fit = twist_fit(odom, check)
    if fit is None:
        return None
    err = {"world": fit.world, "body": fit.body}
    other = "body" if twist_frame == "world" else "world"
    if err[twist_frame] <= check.threshold:
        return None
    head = (
        f"{odom.topic}: the twist read as {twist_frame}-frame ({why}) is off the differentiated pose by "
        f"{err[twist_frame]:.2f} m/s (median of {fit.samples} samples)"
    )
    if fit.twist < 0.05 and fit.speed > check.threshold:
        return (
            f"{head}: the twist is zero while the pose moves at {fit.speed:.2f} m/s (FAST-LIO publishes "
            f"none), so the filters and the proprioception get no velocity"
        )
    if err[other] <= check.threshold:
        return f"{head}; read as {other}-frame it fits ({err[other]:.2f} m/s): pass --twist-frame {other}"
    return f"{head}; read as {other}-frame it is off by {err[other]:.2f} m/s too: neither convention fits"
