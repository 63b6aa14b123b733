"""Time alignment of a flight log into policy-rate frames (docs/log_schema.md).

:func:`align` turns a :class:`~psto_mj.sim2real.logio.FlightLog` into a :class:`FrameStream`: one
:class:`Frame` per policy step at ``rate_hz`` (10 Hz), from the first stamp at which every replayed
pursuer has both its odometry and a cloud, to the last at which all of them still have both. Clouds
are streamed (at most one decoded cloud per pursuer is held at a time).

What a frame at time t holds, per pursuer i (the rules the replay and the recorder share):

* **Own cloud** -- the newest ``/quad{i}/cloud_registered_body`` stamped at or before t (reused while
  newer ones are missing), converted from the body/IMU frame Swarm-LIO publishes to the sensor (PSTO)
  frame by subtracting ``lidar_offset`` (default :data:`psto_mj.tasks.lidar.LIDAR_OFFSET`, the LiDAR
  0.09 m above the centre of mass; a real airframe passes its own IMU-to-LiDAR translation).
* **Own odometry** -- the newest own message stamped at or before t (nearest-before: causal, like the
  onboard policy, which never sees the next estimate). Own data is onboard, so receive times do not gate it.
* **Messages** -- teammates' and the evader's odometry *as received*: a message becomes usable at the
  first frame whose time is >= its receive (log) time, and is then fused with its header stamp, so
  delays, jitter, reordering and gaps reach the filters as they happened. A log has one receive time
  per message, so every pursuer receives it at that time.
* **Evader observation** -- the evader topic carries the state that was shared. Pursuer i observes the
  evader at a frame when an evader message that became usable at this frame lies within
  ``evader_range`` (10 m, the LiDAR range) of i's LiDAR origin at the frame. A message observed by
  nobody is dropped; one observed by anyone goes to every pursuer (observations are shared over the link).
  Line of sight is not checked (a log has no map): the recorder writes the evader's state only at
  steps where some pursuer saw it (range and line of sight), so a recorded episode replays the same.

Times: stamps within ``tolerance`` (1 us) of a frame time count as at that frame -- float-second
writers put stamps a few hundred ns off the grid at epoch times. The estimator runs on a clock
relative to the first frame, ``k / rate_hz`` at frame k, and stamps on the grid map to exactly those
values: the simulator's clock is ``step * control_dt``, so a recorded episode sees the same floats.

Missing pursuers: a pursuer with odometry but no cloud is a teammate only (its states reach the
others; it gets no PSTO); one with neither, or a cloud but no odometry, is never heard of. Each case
warns with :class:`MissingTeammateWarning` (``strict=True`` raises instead); if no pursuer has both
topics, or the evader has no odometry topic, :class:`~psto_mj.sim2real.logio.LogFormatError` names
the missing topics.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from psto_mj.geometry import quat_to_mat
from psto_mj.sim2real.logio import CloudFrame, FlightLog, LogFormatError, LogWarning, Odometry
from psto_mj.sim2real.schema import cloud_topic, odom_topic
from psto_mj.tasks.lidar import LIDAR_OFFSET
from psto_mj.validation import check_positive, check_real, check_vector

__all__ = ["Deliveries", "Frame", "FrameConfig", "FrameStream", "MissingTeammateWarning", "align"]


class MissingTeammateWarning(LogWarning):
    """A listed pursuer lacks its odometry or cloud topic; it is replayed as a teammate only or not at all."""


@dataclass(frozen=True)
class FrameConfig:
    """How a log is cut into frames."""

    rate_hz: float = 10.0
    """Policy rate (the simulator's 1 / control_dt)."""
    lidar_offset: tuple[float, float, float] = tuple(LIDAR_OFFSET.tolist())  # type: ignore[assignment]
    """LiDAR origin in the body (odometry) frame, m: cloud points minus this are sensor-frame points."""
    evader_range: float = 10.0
    """A pursuer observes a shared evader state within this distance of its LiDAR, m."""
    tolerance: float = 1e-6
    """Stamps this close to a frame time count as at that frame, s."""

    def __post_init__(self) -> None:
        o = "FrameConfig"
        check_real(o, "rate_hz", self.rate_hz, 0.1, 1000.0)
        check_vector(o, "lidar_offset", self.lidar_offset, 3)
        check_positive(o, ("evader_range", self.evader_range))
        check_real(o, "tolerance", self.tolerance, 0.0, 0.5 / self.rate_hz, hi_open=True)


class Deliveries(NamedTuple):
    """Messages that became usable at one frame, in arrival order (receive time, then stamp)."""

    subject: np.ndarray  # (M,) team index of the pursuer the state is about, or P for the evader
    stamp: np.ndarray  # (M,) header stamp on the relative clock, s
    log_time: np.ndarray  # (M,) receive time on the relative clock, s
    pos: np.ndarray  # (M, 3) world frame
    vel: np.ndarray  # (M, 3) world frame

    def __len__(self) -> int:
        return int(self.subject.shape[0])


@dataclass
class Frame:
    """Everything the replay needs at one policy step; per-pursuer arrays are (P, ...)."""

    index: int
    t: float  # relative clock, s: index / rate_hz
    t_ns: int  # absolute frame time on the log's clock, ns
    clouds: list[np.ndarray]  # sensor-frame (Ni, 3) float32 clouds; empty for pursuers not replayed
    pos: np.ndarray  # own odometry, world frame (zeros where unknown)
    quat: np.ndarray  # (w, x, y, z), identity where unknown
    vel: np.ndarray  # world frame
    omega: np.ndarray  # twist.angular as logged (body rates)
    origin: np.ndarray  # LiDAR origin in the world: pos + R lidar_offset
    replayed: np.ndarray  # (P,) bool: has a cloud and odometry, gets a PSTO and an action
    known: np.ndarray  # (P,) bool: own odometry known at this frame
    cloud_age: np.ndarray  # (P,) s since the cloud's stamp (inf if none)
    odom_age: np.ndarray  # (P,) s since the own odometry's stamp (inf if none)
    messages: Deliveries
    evader_observed: np.ndarray  # (P,) bool


def _odometry_or_none(log: FlightLog, drone: int) -> tuple[Odometry | None, str]:
    if odom_topic(drone) not in log.topics:
        return None, f"no topic {odom_topic(drone)}"
    try:
        return log.odometry(drone), ""
    except LogFormatError as err:  # the topic exists but nothing in it is readable
        return None, str(err)


class FrameStream:
    """Policy-rate frames of one log for a team; iterate it (once per pass) to get :class:`Frame` s.

    Args:
        log: an opened flight log.
        pursuers: drone ids of the team, in the order of the output rows.
        evader: drone id of the evader.
        cfg: alignment settings.
        strict: raise :class:`LogFormatError` instead of warning about a missing pursuer topic.
    """

    def __init__(
        self,
        log: FlightLog,
        pursuers: Sequence[int],
        evader: int,
        cfg: FrameConfig | None = None,
        *,
        strict: bool = False,
    ) -> None:
        self.log, self.cfg = log, cfg or FrameConfig()
        self.pursuers, self.evader = tuple(int(p) for p in pursuers), int(evader)
        if not self.pursuers:
            raise ValueError("at least one pursuer id is needed")
        if len(set(self.pursuers)) != len(self.pursuers):
            raise ValueError(f"pursuer ids repeat: {list(self.pursuers)}")
        if self.evader in self.pursuers:
            raise ValueError(f"drone {self.evader} cannot be both a pursuer and the evader")
        n = len(self.pursuers)
        self.period_ns = int(round(1e9 / self.cfg.rate_hz))
        self.dt = 1.0 / self.cfg.rate_hz
        self._tol_ns = int(round(self.cfg.tolerance * 1e9))

        evader_odom, why = _odometry_or_none(log, self.evader)
        if evader_odom is None:
            raise LogFormatError(f"{log.path}: the evader (drone {self.evader}): {why}; {self._ids_hint()}")
        self.odom: list[Odometry | None] = []
        self.cloud_streams = []
        problems = []
        for d in self.pursuers:
            odom, why_odom = _odometry_or_none(log, d)
            has_cloud = cloud_topic(d) in log.topics
            stream = log.clouds(d) if has_cloud else None
            if stream is not None and len(stream) == 0:
                stream = None
            if odom is None and stream is None:
                problems.append(f"pursuer {d}: {why_odom} and no readable {cloud_topic(d)}; never heard of")
            elif odom is None:
                problems.append(f"pursuer {d}: {why_odom}; its cloud cannot be placed, never heard of")
                stream = None
            elif stream is None:
                problems.append(f"pursuer {d}: no readable {cloud_topic(d)}; a teammate only (no PSTO)")
            self.odom.append(odom)
            self.cloud_streams.append(stream)
        self.replayed = np.array([s is not None for s in self.cloud_streams])
        self.heard = np.array([o is not None for o in self.odom])
        if not self.replayed.any():
            raise LogFormatError(f"{log.path}: no pursuer can be replayed: {'; '.join(problems)}")
        for text in problems:
            if strict:
                raise LogFormatError(f"{log.path}: {text} (strict mode)")
            warnings.warn(MissingTeammateWarning(f"{log.path}: {text}"), stacklevel=3)

        # The common span of the replayed pursuers' own streams.
        firsts, lasts = [], []
        for o, s in zip(self.odom, self.cloud_streams):
            if s is not None:
                firsts += [int(o.stamp_ns[0]), int(s.stamp_ns[0])]  # type: ignore[union-attr]
                lasts += [int(o.stamp_ns[-1]), int(s.stamp_ns[-1])]  # type: ignore[union-attr]
        self.t0_ns, self.t_end_ns = max(firsts), min(lasts)
        if self.t_end_ns + self._tol_ns < self.t0_ns:
            raise LogFormatError(
                f"{log.path}: the pursuers' odometry and clouds share no time span (one stream ends at "
                f"{self.t_end_ns / 1e9:.3f} s before another starts at {self.t0_ns / 1e9:.3f} s)"
            )
        self.num_frames = (self.t_end_ns + self._tol_ns - self.t0_ns) // self.period_ns + 1
        self._messages = self._message_table(evader_odom, n)

    def _ids_hint(self) -> str:
        return f"drone ids in this log: {', '.join(map(str, self.log.drone_ids())) or 'none'}"

    def __len__(self) -> int:
        return int(self.num_frames)

    @property
    def times_ns(self) -> np.ndarray:
        """(T,) absolute frame times, ns."""
        return self.t0_ns + np.arange(len(self), dtype=np.int64) * self.period_ns

    def relative(self, stamp_ns: np.ndarray) -> np.ndarray:
        """Stamps (ns) on the replay's relative clock, s; stamps on the frame grid give exactly k / rate."""
        d = np.asarray(stamp_ns, np.int64) - self.t0_ns
        k = np.rint(d / self.period_ns)
        on_grid = np.abs(d - k.astype(np.int64) * self.period_ns) <= self._tol_ns
        return np.where(on_grid, k * self.dt, d / 1e9)

    def _message_table(self, evader_odom: Odometry, n: int) -> dict[str, np.ndarray]:
        """Every teammate and evader message, sorted by (receive time, stamp, subject)."""
        parts = [(j, o) for j, o in enumerate(self.odom) if o is not None] + [(n, evader_odom)]
        subj = np.concatenate([np.full(len(o), j) for j, o in parts])
        stamp = np.concatenate([o.stamp_ns for _, o in parts])
        recv = np.concatenate([(np.round(o.log_time * 1e9)).astype(np.int64) for _, o in parts])
        order = np.lexsort((subj, stamp, recv))
        table = {
            "subject": subj[order],
            "stamp_ns": stamp[order],
            "recv_ns": recv[order],
            "pos": np.concatenate([o.pos for _, o in parts])[order],
            "vel": np.concatenate([o.vel for _, o in parts])[order],
        }
        table["stamp"] = self.relative(table["stamp_ns"])
        table["log_time"] = self.relative(table["recv_ns"])
        return table

    def __iter__(self) -> Iterator[Frame]:
        cfg, n = self.cfg, len(self.pursuers)
        offset = np.asarray(cfg.lidar_offset, np.float64)
        offset32 = offset.astype(np.float32)
        cursors = [_CloudCursor(s) if s is not None else None for s in self.cloud_streams]
        empty = np.zeros((0, 3), np.float32)
        msg, first_unused = self._messages, 0
        for k in range(len(self)):
            t_ns = self.t0_ns + k * self.period_ns
            horizon = t_ns + self._tol_ns
            pos, vel, omega = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
            quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
            known = np.zeros(n, bool)
            odom_age, cloud_age = np.full(n, np.inf), np.full(n, np.inf)
            for i, o in enumerate(self.odom):
                if o is None:
                    continue
                j = int(np.searchsorted(o.stamp_ns, horizon, side="right")) - 1
                if j >= 0:
                    pos[i], quat[i], vel[i], omega[i] = o.pos[j], o.quat[j], o.vel[j], o.ang_vel[j]
                    known[i], odom_age[i] = True, (t_ns - int(o.stamp_ns[j])) / 1e9
            clouds = []
            for i, cur in enumerate(cursors):
                cf = cur.at(horizon) if cur is not None else None
                if cf is None:
                    clouds.append(empty)
                    continue
                clouds.append(cf.points - offset32)  # body (IMU) frame -> sensor frame, float32
                cloud_age[i] = t_ns / 1e9 - cf.t
            # The PSTO frame's origin, computed as the simulator's perception computes it.
            origin = pos + quat_to_mat(quat) @ offset
            last = int(np.searchsorted(msg["recv_ns"], horizon, side="right"))
            sel = slice(first_unused, last)
            first_unused = last
            delivered, observed = self._observe(msg, sel, origin, known & self.replayed, n)
            yield Frame(
                k, k * self.dt, t_ns, clouds, pos, quat, vel, omega, origin,
                self.replayed.copy(), known, cloud_age, odom_age, delivered, observed,
            )  # fmt: skip

    def _observe(
        self, msg: dict[str, np.ndarray], sel: slice, origin: np.ndarray, observers: np.ndarray, n: int
    ) -> tuple[Deliveries, np.ndarray]:
        """This frame's deliveries with the evader rule applied, and who observed the evader."""
        subj = msg["subject"][sel]
        keep = np.ones(subj.shape[0], bool)
        observed = np.zeros(n, bool)
        ev = np.flatnonzero(subj == n)
        if ev.size:
            dist = np.linalg.norm(msg["pos"][sel][ev, None, :] - origin[None], axis=-1)  # (E, P)
            seen = (dist <= self.cfg.evader_range) & observers[None]
            keep[ev] = seen.any(axis=1)
            observed = seen.any(axis=0)
        d = Deliveries(
            subj[keep], msg["stamp"][sel][keep], msg["log_time"][sel][keep],
            msg["pos"][sel][keep], msg["vel"][sel][keep],
        )  # fmt: skip
        return d, observed


class _CloudCursor:
    """The newest cloud of one stream stamped at or before a (non-decreasing) time, decoded lazily."""

    def __init__(self, stream) -> None:
        self._stamps = stream.stamp_ns
        self._it = stream.frames()
        self._index = -1  # index of self._current in the stream
        self._current: CloudFrame | None = None

    def at(self, t_ns: int) -> CloudFrame | None:
        want = int(np.searchsorted(self._stamps, t_ns, side="right")) - 1
        while self._index < want:
            self._current = next(self._it)
            self._index += 1
        return self._current if want >= 0 else None


def align(
    log: FlightLog,
    pursuers: Sequence[int],
    evader: int,
    cfg: FrameConfig | None = None,
    *,
    strict: bool = False,
) -> FrameStream:
    """Frames of ``log`` for the team ``pursuers`` chasing ``evader`` (see the module docstring)."""
    return FrameStream(log, pursuers, evader, cfg, strict=strict)
