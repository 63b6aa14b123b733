"""Time alignment of flight logs into policy-rate frames (docs/log_schema.md).

:func:`align` turns a :class:`~psto_mj.sim2real.logio.FlightLog` (or a
:class:`~psto_mj.sim2real.profiles.Team`: several logs, any topic profile) into a :class:`FrameStream`:
one :class:`Frame` per policy step at ``rate_hz`` (10 Hz), from the first stamp at which every replayed
pursuer has both its odometry and a cloud, to the last at which all of them still have both. Clouds
are streamed (at most one decoded cloud per pursuer is held at a time).

What a frame at time t holds, per pursuer i (the rules the replay and the recorder share):

* **Own cloud** -- the newest cloud stamped at or before t (reused while newer ones are missing),
  converted to the sensor (PSTO) frame -- body axes at the LiDAR origin -- with the pursuer's
  :class:`~psto_mj.sim2real.conventions.Extrinsic`: a body-frame cloud minus its translation (default
  :data:`psto_mj.tasks.lidar.LIDAR_OFFSET`, the simulated LiDAR 0.09 m above the centre of mass), a
  LiDAR-frame cloud rotated by its rotation.
* **Own odometry** -- the newest own message stamped at or before t (nearest-before: causal, like the
  onboard policy, which never sees the next estimate). Own data is onboard, so receive times do not gate
  it. Velocities are world-frame, whatever twist convention the log uses (the profile says).
* **Fresh** -- own cloud and odometry each at most ``stale_after`` (2 s) old; a pursuer that is not
  fresh at a frame gets no PSTO and no action there (its row is invalid).
* **Messages** -- teammates' and the evader's odometry *as received*: a message becomes usable at the
  first frame whose time is >= its receive (log) time, and is then fused with its header stamp, so
  delays, jitter, reordering and gaps reach the filters as they happened. A log has one receive time
  per message, so every pursuer receives it at that time. A receive time further than ``max_delay``
  (5 s) from its stamp plus the topic's median delay is a clock jump of one of the two clocks: the
  message is delivered at its stamp plus the median delay instead (a warning counts them).
* **Evader observation** -- the evader topic carries the state that was shared. Pursuer i observes the
  evader at a frame when an evader message that became usable at this frame lies within
  ``evader_range`` (10 m, the LiDAR range) of i's LiDAR origin at the frame. A message observed by
  nobody is dropped; one observed by anyone goes to every pursuer (observations are shared over the link).
  Line of sight is not checked (a log has no map): the recorder writes the evader's state only at
  steps where some pursuer saw it (range and line of sight), so a recorded episode replays the same.
  Without an evader (``evader=None``) the intent channel holds the teammates only, and a
  :class:`NoEvaderWarning` says so.

Gaps and clock jumps: where none of the replayed pursuers' own streams has a stamp for longer than
``max_gap`` (2 s), the frame grid skips ahead to the next stamp (a :class:`~psto_mj.sim2real.logio.
LogClockWarning` lists the gaps), so the number of frames -- and the memory -- follows the data, not the
clock: a clock that jumps by days adds no frames.

Times: stamps within ``tolerance`` (1 us) of a frame time count as at that frame -- float-second
writers put stamps a few hundred ns off the grid at epoch times. The estimator runs on a clock
relative to the first frame, ``k / rate_hz`` at frame k of the grid, and stamps on the grid map to
exactly those values: the simulator's clock is ``step * control_dt``, so a recorded episode sees the
same floats.

Missing pursuers: a pursuer with odometry but no cloud is a teammate only (its states reach the
others; it gets no PSTO); one with neither, or a cloud but no odometry, is never heard of. Each case
warns with :class:`MissingTeammateWarning` (``strict=True`` raises instead); if no pursuer has both
topics, or a named evader has no odometry, :class:`~psto_mj.sim2real.logio.LogFormatError` names the
missing topics, the profile and what the logs have.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from psto_mj.geometry import quat_to_mat
from psto_mj.sim2real.conventions import Extrinsic
from psto_mj.sim2real.logio import (
    CloudFrame,
    FlightLog,
    LogClockWarning,
    LogCorruptionWarning,
    LogFormatError,
    LogWarning,
    Odometry,
)
from psto_mj.sim2real.profiles import DEFAULT_PROFILE, DroneSource, Team, resolve_team
from psto_mj.tasks.lidar import LIDAR_OFFSET
from psto_mj.validation import check_positive, check_real, check_vector

__all__ = [
    "Deliveries",
    "Frame",
    "FrameConfig",
    "FrameStream",
    "MissingTeammateWarning",
    "NoEvaderWarning",
    "align",
]


class MissingTeammateWarning(LogWarning):
    """A listed pursuer lacks its odometry or cloud topic; it is replayed as a teammate only or not at all."""


class NoEvaderWarning(LogWarning):
    """The replay runs without an evader: the intent channel holds the teammates only."""


@dataclass(frozen=True)
class FrameConfig:
    """How a log is cut into frames."""

    rate_hz: float = 10.0
    """Policy rate (the simulator's 1 / control_dt)."""
    lidar_offset: tuple[float, float, float] = tuple(LIDAR_OFFSET.tolist())  # type: ignore[assignment]
    """LiDAR origin in the body (odometry) frame, m, when :class:`FrameStream` is given a bare log (a
    :class:`~psto_mj.sim2real.profiles.Team` carries each pursuer's own extrinsic)."""
    evader_range: float = 10.0
    """A pursuer observes a shared evader state within this distance of its LiDAR, m."""
    tolerance: float = 1e-6
    """Stamps this close to a frame time count as at that frame, s."""
    stale_after: float = 2.0
    """Own cloud or odometry older than this (s) makes the pursuer's row invalid at that frame (twice the
    teammate tracks' lifetime: an own estimate that old is an outage, not a delay)."""
    max_gap: float = 2.0
    """No own stamp of any replayed pursuer for longer than this (s): the frame grid skips the gap."""
    max_delay: float = 5.0
    """A receive time further than this (s) from stamp + median delay is a clock jump, not a delay."""

    def __post_init__(self) -> None:
        o = "FrameConfig"
        check_real(o, "rate_hz", self.rate_hz, 0.1, 1000.0)
        check_vector(o, "lidar_offset", self.lidar_offset, 3)
        check_positive(
            o,
            ("evader_range", self.evader_range),
            ("stale_after", self.stale_after),
            ("max_gap", self.max_gap),
            ("max_delay", self.max_delay),
        )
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

    index: int  # row of the output
    t: float  # relative clock, s: k / rate_hz at grid step k
    t_ns: int  # absolute frame time on the log's clock, ns
    clouds: list[np.ndarray]  # sensor-frame (Ni, 3) float32 clouds; empty for pursuers not replayed
    pos: np.ndarray  # own odometry, world frame (zeros where unknown)
    quat: np.ndarray  # (w, x, y, z), identity where unknown
    vel: np.ndarray  # world frame
    omega: np.ndarray  # twist.angular as logged (body rates)
    origin: np.ndarray  # LiDAR origin in the world: pos + R extrinsic translation
    replayed: np.ndarray  # (P,) bool: has a cloud and odometry, gets a PSTO and an action
    known: np.ndarray  # (P,) bool: own odometry known at this frame
    fresh: np.ndarray  # (P,) bool: own cloud and odometry at most stale_after old
    cloud_age: np.ndarray  # (P,) s since the cloud's stamp (inf if none)
    odom_age: np.ndarray  # (P,) s since the own odometry's stamp (inf if none)
    messages: Deliveries
    evader_observed: np.ndarray  # (P,) bool


def _odometry_or_none(src: DroneSource | None) -> tuple[Odometry | None, str]:
    if src is None:
        return None, "no log"
    if not src.has_state():
        return None, f"no topic {src.state_topic}"
    try:
        return src.odometry(), ""
    except LogFormatError as err:  # the topic exists but nothing in it is usable
        return None, str(err)


class FrameStream:
    """Policy-rate frames of a team's logs; iterate it (once per pass) to get :class:`Frame` s.

    Args:
        team: a :class:`~psto_mj.sim2real.profiles.Team` (logs resolved with a profile), or one opened
            flight log in the default profile (its extrinsic ``cfg.lidar_offset``).
        pursuers: drone ids of the team, in the order of the output rows.
        evader: drone id of the evader, or None to replay without one.
        cfg: alignment settings.
        strict: raise :class:`LogFormatError` instead of warning about a missing pursuer topic.
    """

    def __init__(
        self,
        team: Team | FlightLog,
        pursuers: Sequence[int],
        evader: int | None,
        cfg: FrameConfig | None = None,
        *,
        strict: bool = False,
    ) -> None:
        self.cfg = cfg or FrameConfig()
        self.pursuers = tuple(int(p) for p in pursuers)
        self.evader = None if evader is None else int(evader)
        if not self.pursuers:
            raise ValueError("at least one pursuer id is needed")
        if len(set(self.pursuers)) != len(self.pursuers):
            raise ValueError(f"pursuer ids repeat: {list(self.pursuers)}")
        if self.evader in self.pursuers:
            raise ValueError(f"drone {self.evader} cannot be both a pursuer and the evader")
        if isinstance(team, FlightLog):
            team = resolve_team(
                [team], self.pursuers, self.evader, DEFAULT_PROFILE, lidar_offset=self.cfg.lidar_offset
            )
        self.team = team
        self.log = team.logs[0] if team.logs else None  # the log, for one-log teams
        where = self.log.path if len(team.logs) == 1 else "the logs"  # type: ignore[union-attr]
        n = len(self.pursuers)
        self.period_ns = int(round(1e9 / self.cfg.rate_hz))
        self.dt = 1.0 / self.cfg.rate_hz
        self._tol_ns = int(round(self.cfg.tolerance * 1e9))

        evader_odom = None
        if self.evader is not None:
            src = team.source(self.evader)
            evader_odom, why = _odometry_or_none(src)
            if evader_odom is None:
                place = src.log.path if src is not None else where
                there = team.describe_topics(self.evader)
                raise LogFormatError(
                    f"{place}: the evader (drone {self.evader}): {why}; {there}. Omit --evader to replay "
                    f"with the teammates only"
                )
        else:
            warnings.warn(
                NoEvaderWarning(
                    "no evader: the replay runs with the intent channel holding the teammates only"
                ),
                stacklevel=3,
            )
        self.odom: list[Odometry | None] = []
        self.cloud_streams = []
        self.extrinsics: list[Extrinsic] = []
        self.cloud_frames: list[str] = []
        problems = []
        for d in self.pursuers:
            src = team.source(d)
            odom, why_odom = _odometry_or_none(src)
            has_cloud = src is not None and src.has_cloud()
            stream = src.log.clouds(src.cloud_topic) if has_cloud else None  # type: ignore[union-attr, arg-type]
            if stream is not None and len(stream) == 0:
                stream = None
            cloud = src.cloud_topic if src is not None else "cloud"
            if src is None:
                problems.append(f"pursuer {d}: no log; never heard of")
            elif odom is None and stream is None:
                problems.append(f"pursuer {d}: {why_odom} and no readable {cloud}; never heard of")
            elif odom is None:
                problems.append(f"pursuer {d}: {why_odom}; its cloud cannot be placed, never heard of")
                stream = None
            elif stream is None:
                problems.append(f"pursuer {d}: no readable {cloud}; a teammate only (no PSTO)")
            self.odom.append(odom)
            self.cloud_streams.append(stream)
            self.extrinsics.append(src.extrinsic if src is not None else Extrinsic())
            self.cloud_frames.append(src.cloud_frame if src is not None else "body")
        self.replayed = np.array([s is not None for s in self.cloud_streams])
        self.heard = np.array([o is not None for o in self.odom])
        if not self.replayed.any():
            details = "; ".join(problems)
            raise LogFormatError(
                f"{where}: no pursuer can be replayed: {details}; {team.describe_topics(self.pursuers[0])}"
            )
        for text in problems:
            if strict:
                raise LogFormatError(f"{where}: {text} (strict mode)")
            warnings.warn(MissingTeammateWarning(f"{where}: {text}"), stacklevel=3)

        # The common span of the replayed pursuers' own streams.
        firsts, lasts = [], []
        for o, s in zip(self.odom, self.cloud_streams):
            if s is not None:
                firsts += [int(o.stamp_ns[0]), int(s.stamp_ns[0])]  # type: ignore[union-attr]
                lasts += [int(o.stamp_ns[-1]), int(s.stamp_ns[-1])]  # type: ignore[union-attr]
        self.t0_ns, self.t_end_ns = max(firsts), min(lasts)
        if self.t_end_ns + self._tol_ns < self.t0_ns:
            raise LogFormatError(
                f"{where}: the pursuers' odometry and clouds share no time span (one stream ends at "
                f"{self.t_end_ns / 1e9:.3f} s before another starts at {self.t0_ns / 1e9:.3f} s); if the "
                f"logs' clocks disagree, pass --align-clocks"
            )
        self.grid = self._grid()
        self._messages = self._message_table(evader_odom, n)

    def _grid(self) -> np.ndarray:
        """Grid steps k of the frames: the span, minus gaps longer than max_gap (pauses, clock jumps)."""
        lo, hi = self.t0_ns - self._tol_ns, self.t_end_ns + self._tol_ns
        own = [o.stamp_ns for o, s in zip(self.odom, self.cloud_streams) if s is not None]  # type: ignore[union-attr]
        own += [s.stamp_ns for s in self.cloud_streams if s is not None]
        stamps = np.unique(np.concatenate(own))
        stamps = stamps[(stamps >= lo) & (stamps <= hi)]
        gaps = np.flatnonzero(np.diff(stamps) > int(self.cfg.max_gap * 1e9))
        starts = np.concatenate([[self.t0_ns], stamps[gaps + 1]])
        ends = np.concatenate([stamps[gaps], [self.t_end_ns]])
        k0 = -((self._tol_ns + self.t0_ns - starts) // self.period_ns)  # ceil((start - tol - t0) / period)
        k1 = (ends + self._tol_ns - self.t0_ns) // self.period_ns
        grid = np.concatenate([np.arange(a, b + 1, dtype=np.int64) for a, b in zip(k0, k1, strict=True)])
        if gaps.size:
            widths = (stamps[gaps + 1] - stamps[gaps]) / 1e9
            big = int(np.argmax(widths))
            warnings.warn(
                LogClockWarning(
                    f"the pursuers' own streams have {gaps.size} gap(s) longer than {self.cfg.max_gap:g} s "
                    f"(largest {widths[big]:.3f} s, from stamp {stamps[gaps[big]] / 1e9:.3f} s: a clock jump "
                    f"or a recording pause); the replay skips them ({grid.size} frames in {gaps.size + 1} "
                    f"segments)"
                ),
                stacklevel=4,
            )
        return grid

    def _ids_hint(self) -> str:
        return self.team.available()

    def __len__(self) -> int:
        return int(self.grid.shape[0])

    @property
    def num_frames(self) -> int:
        return len(self)

    @property
    def times_ns(self) -> np.ndarray:
        """(T,) absolute frame times, ns."""
        return self.t0_ns + self.grid * self.period_ns

    def relative(self, stamp_ns: np.ndarray) -> np.ndarray:
        """Stamps (ns) on the replay's relative clock, s; stamps on the frame grid give exactly k / rate."""
        d = np.asarray(stamp_ns, np.int64) - self.t0_ns
        k = np.rint(d / self.period_ns)
        on_grid = np.abs(d - k.astype(np.int64) * self.period_ns) <= self._tol_ns
        return np.where(on_grid, k * self.dt, d / 1e9)

    def _message_table(self, evader_odom: Odometry | None, n: int) -> dict[str, np.ndarray]:
        """Every teammate and evader message, sorted by (receive time, stamp, subject)."""
        parts = [(j, o) for j, o in enumerate(self.odom) if o is not None]
        parts += [(n, evader_odom)] if evader_odom is not None else []
        subj = np.concatenate([np.full(len(o), j) for j, o in parts])
        stamp = np.concatenate([o.stamp_ns for _, o in parts])
        recvs, jumps = [], []
        for _, o in parts:
            recv = np.round(o.log_time * 1e9).astype(np.int64)
            lag = recv - o.stamp_ns
            med = int(np.median(lag))
            jumped = np.abs(lag - med) > int(self.cfg.max_delay * 1e9)
            if jumped.any():  # one of the two clocks jumped: deliver at the stamp plus the usual delay
                recv = np.where(jumped, o.stamp_ns + med, recv)
                jumps.append(f"{o.topic}: {int(jumped.sum())}")
            recvs.append(recv)
        recv = np.concatenate(recvs)
        if jumps:
            warnings.warn(
                LogClockWarning(
                    f"receive times more than {self.cfg.max_delay:g} s off their stamps (clock jumps) for "
                    f"{', '.join(jumps)} message(s); delivered at the stamp plus the median delay"
                ),
                stacklevel=4,
            )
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

    def _origins(self, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """LiDAR origins in the world, computed as the simulator's perception computes them."""
        offsets = np.array([e.translation for e in self.extrinsics], np.float64)
        if (offsets == offsets[0]).all():
            return pos + quat_to_mat(quat) @ offsets[0]
        return np.stack([pos[i] + quat_to_mat(quat[i]) @ offsets[i] for i in range(len(offsets))])

    def __iter__(self) -> Iterator[Frame]:
        cfg, n = self.cfg, len(self.pursuers)
        stale_ns = int(cfg.stale_after * 1e9)
        cursors = [_CloudCursor(s) if s is not None else None for s in self.cloud_streams]
        empty = np.zeros((0, 3), np.float32)
        msg, first_unused = self._messages, 0
        for row, k in enumerate(self.grid.tolist()):
            t_ns = self.t0_ns + k * self.period_ns
            horizon = t_ns + self._tol_ns
            pos, vel, omega = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
            quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
            known = np.zeros(n, bool)
            odom_age, cloud_age = np.full(n, np.inf), np.full(n, np.inf)
            fresh = np.zeros(n, bool)
            for i, o in enumerate(self.odom):
                if o is None:
                    continue
                j = int(np.searchsorted(o.stamp_ns, horizon, side="right")) - 1
                if j >= 0:
                    pos[i], quat[i], vel[i], omega[i] = o.pos[j], o.quat[j], o.vel[j], o.ang_vel[j]
                    known[i], odom_age[i] = True, (t_ns - int(o.stamp_ns[j])) / 1e9
                    fresh[i] = t_ns - int(o.stamp_ns[j]) <= stale_ns
            clouds = []
            for i, cur in enumerate(cursors):
                cf = cur.at(horizon) if cur is not None else None
                if cf is None:
                    clouds.append(empty)
                    fresh[i] = False
                    continue
                # body (IMU) or LiDAR frame -> sensor frame (body axes at the LiDAR origin), float32
                clouds.append(self.extrinsics[i].to_sensor(cf.points, self.cloud_frames[i]))
                cloud_age[i] = t_ns / 1e9 - cf.t
                fresh[i] &= t_ns - int(self.cloud_streams[i].stamp_ns[cur.index]) <= stale_ns  # type: ignore[union-attr]
            origin = self._origins(pos, quat)
            last = int(np.searchsorted(msg["recv_ns"], horizon, side="right"))
            sel = slice(first_unused, last)
            first_unused = last
            delivered, observed = self._observe(msg, sel, origin, known & self.replayed & fresh, n)
            yield Frame(
                row, k * self.dt, t_ns, clouds, pos, quat, vel, omega, origin,
                self.replayed.copy(), known, fresh, cloud_age, odom_age, delivered, observed,
            )  # fmt: skip
        failed = {s.topic: c.failed for s, c in zip(self.cloud_streams, cursors) if c and c.failed}  # type: ignore[union-attr]
        if failed:
            listing = ", ".join(f"{t}: {c}" for t, c in failed.items())
            warnings.warn(
                LogCorruptionWarning(
                    f"clouds that do not deserialise ({listing}); the previous cloud stood in"
                ),
                stacklevel=2,
            )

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
    """The newest decodable cloud of one stream stamped at or before a (non-decreasing) time, decoded
    lazily; ``index`` is that cloud's position in the stream."""

    def __init__(self, stream) -> None:
        self._stamps = stream.stamp_ns
        self._it = stream.frames_or_none()
        self._read = -1  # position of the last cloud read from the stream
        self.index = -1
        self.failed = 0
        self._current: CloudFrame | None = None

    def at(self, t_ns: int) -> CloudFrame | None:
        want = int(np.searchsorted(self._stamps, t_ns, side="right")) - 1
        while self._read < want:
            cf = next(self._it)
            self._read += 1
            if cf is None:
                self.failed += 1  # keep the previous cloud (it ages, and goes stale)
            else:
                self._current, self.index = cf, self._read
        return self._current


def align(
    log: Team | FlightLog,
    pursuers: Sequence[int],
    evader: int | None,
    cfg: FrameConfig | None = None,
    *,
    strict: bool = False,
) -> FrameStream:
    """Frames of ``log`` for the team ``pursuers`` chasing ``evader`` (see the module docstring)."""
    return FrameStream(log, pursuers, evader, cfg, strict=strict)
