"""Flight-log reading for the sim-to-real replay (docs/log_schema.md): the public API and the log CLI.

Reading -- :func:`open_log` takes a rosbag2 folder (MCAP or sqlite3 storage), a bare ``.mcap`` file or
a ROS 1 ``.bag`` and returns a :class:`FlightLog` (topics, drone ids, :class:`Odometry` arrays from
``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` topics, :class:`CloudStream` of
:class:`CloudFrame`). Topics are named directly or, as drone ids, in the default profile's names.
Damage found while opening (cut-short file, CRC failure, garbage) is reported with a
:class:`LogTruncatedWarning` / :class:`LogCorruptionWarning` per kind (or raises
:class:`LogFormatError` with ``strict=True``). The bytes come from :mod:`.log_sources`: the MCAP
record parser with chunk recovery (rosbags refuses an MCAP without footer and aborts at the first
damaged chunk), and rosbags' AnyReader for sqlite3 and ROS 1 bags.

Times: ``t`` is the header stamp (float64 s; exact ``stamp_ns`` alongside), ``log_time`` the time the
recorder received the message (the replay models delays with it). Each topic is sorted by header stamp
(stable, so ties keep receive order) and a message repeating an earlier stamp is dropped, keeping the
first received; both repairs are reported with a :class:`LogStampWarning`. Odometry messages with a
non-finite value in any field, or a quaternion whose norm is off 1 by more than :data:`QUAT_TOLERANCE`,
are dropped with a :class:`LogValueWarning` (``strict=True``: refused); near-unit quaternions are
normalised. A topic whose type the log does not define and the type store does not know raises
:class:`UnknownMessageTypeError` (register the definition with :func:`.schema.register_types`).

Writing -- :class:`LogWriter` lives in :mod:`.log_writer` and is re-exported here, as are the error and
warning classes of :mod:`.schema`.

CLI -- ``python -m psto_mj.sim2real.logio LOG`` prints topics, counts, duration, drone ids and warnings.
"""

from __future__ import annotations

import argparse
import struct
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .log_sources import LogSource, TopicInfo, file_source, folder_source
from .log_writer import LogWriter
from .odometry_cdr import decode_odometry, frame_ids
from .pointcloud import decode_livox_custom, decode_pointcloud2
from .schema import (
    CLOUD_TYPE,
    LIVOX_TOPIC,
    LIVOX_TYPE,
    ODOM_TYPE,
    POSE_TYPE,
    LogClockWarning,
    LogCorruptionWarning,
    LogFormatError,
    LogStampWarning,
    LogTruncatedWarning,
    LogValueWarning,
    LogWarning,
    UnknownMessageTypeError,
    cloud_topic,
    drone_id_of,
    odom_topic,
    stamp_to_ns,
)

QUAT_TOLERANCE = 1e-2
"""Quaternions with | |q| - 1 | up to this are normalised; beyond it the message is dropped."""

__all__ = [
    "CloudStream",
    "FlightLog",
    "LogClockWarning",
    "LogCorruptionWarning",
    "LogFormatError",
    "LogStampWarning",
    "LogTruncatedWarning",
    "LogValueWarning",
    "LogWarning",
    "LogWriter",
    "Odometry",
    "TopicInfo",
    "UnknownMessageTypeError",
    "open_log",
]


# ================================================================================================
# The flight log
# ================================================================================================


@dataclass(frozen=True)
class Odometry:
    """One drone's odometry, sorted by header stamp; (T,) times and (T, k) arrays, float64."""

    topic: str
    t: np.ndarray  # (T,) header stamp, s
    stamp_ns: np.ndarray  # (T,) int64 header stamp, ns (exact)
    log_time: np.ndarray  # (T,) receive time, s
    pos: np.ndarray  # (T, 3) world-frame position
    quat: np.ndarray  # (T, 4) orientation, (w, x, y, z), unit norm
    vel: np.ndarray  # (T, 3) twist.linear as recorded (world frame in the default profile, see schema.py)
    ang_vel: np.ndarray  # (T, 3) twist.angular as recorded
    frame_id: str = ""
    child_frame_id: str = ""
    has_twist: bool = True  # False for a PoseStamped topic (vel and ang_vel are zeros)

    def __len__(self) -> int:
        return int(self.t.shape[0])


class CloudFrame(NamedTuple):
    """One decoded cloud with its times."""

    t: float  # header stamp, s
    points: np.ndarray  # (N, 3) float32
    log_time: float  # receive time, s
    frame_id: str


def _stamp_order(stamps: np.ndarray, topic: str) -> np.ndarray:
    """Indices that sort by stamp (stable: ties keep receive order), dropping repeats of a stamp."""
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    keep = np.ones(s.shape[0], bool)
    keep[1:] = s[1:] != s[:-1]
    late = int(np.count_nonzero(stamps[1:] < np.maximum.accumulate(stamps)[:-1])) if stamps.size else 0
    dups = int(keep.size - np.count_nonzero(keep))
    if late or dups:
        warnings.warn(
            LogStampWarning(
                f"{topic}: {late} message(s) arrived out of header-stamp order (sorted by stamp) and {dups} "
                f"repeated an earlier stamp (dropped, keeping the first received)"
            ),
            stacklevel=3,
        )
    return order[keep]


def _odometry_row(m: object, is_pose: bool) -> tuple[tuple[float, ...], int, tuple[str, str]]:
    """(13 values, header stamp ns, (frame_id, child_frame_id)) of one Odometry or PoseStamped message."""
    pose = m.pose if is_pose else m.pose.pose  # type: ignore[attr-defined]
    p, q = pose.position, pose.orientation
    if is_pose:
        row = (p.x, p.y, p.z, q.w, q.x, q.y, q.z, *[0.0] * 6)
    else:
        v, w = m.twist.twist.linear, m.twist.twist.angular  # type: ignore[attr-defined]
        row = (p.x, p.y, p.z, q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z)
    child = "" if is_pose else m.child_frame_id  # type: ignore[attr-defined]
    return row, stamp_to_ns(m.header.stamp), (m.header.frame_id, child)  # type: ignore[attr-defined]


class CloudStream:
    """Clouds of one topic in header-stamp order, decoded one at a time while iterating.

    Creating the stream reads every message's header stamp from its raw bytes (nothing is deserialised;
    MCAP stamps come from the open scan, so no chunk is decompressed again); iterating reads the log
    again and yields ``(t, points)``. Out-of-order messages are held back only until their turn.
    A cloud that does not deserialise is skipped with one warning per pass.
    """

    def __init__(self, log: FlightLog, topic: str, decode: Callable[..., np.ndarray]) -> None:
        self._log, self.topic, self._decode = log, topic, decode
        msgtype = log._known(topic)
        seen, bad = [], 0
        for i, (log_time, raw) in enumerate(log._src.heads(topic)):
            try:
                seen.append((i, log._src.header_stamp_ns(raw, msgtype), log_time))
            except (struct.error, ValueError, IndexError):
                bad += 1
        if bad:
            warnings.warn(
                LogCorruptionWarning(f"{topic}: {bad} message(s) too short to hold a header; skipped"),
                stacklevel=3,
            )
        arr = np.array(seen, np.int64).reshape(-1, 3)
        arr[:, 1] += log.stamp_shift_ns
        arr[:, 2] += log.recv_shift_ns
        keep = _stamp_order(arr[:, 1], topic)
        self._ordinals = arr[keep, 0]
        self.stamp_ns: np.ndarray = arr[keep, 1]
        self.log_time_ns: np.ndarray = arr[keep, 2]
        self.t: np.ndarray = self.stamp_ns / 1e9
        self.log_time: np.ndarray = self.log_time_ns / 1e9

    def __len__(self) -> int:
        return int(self._ordinals.shape[0])

    def frames_or_none(self) -> Iterator[CloudFrame | None]:
        """One entry per indexed cloud, in stamp order: the decoded cloud, or None where it does not
        deserialise (the caller keeps the previous cloud)."""
        rank = {int(o): r for r, o in enumerate(self._ordinals)}
        pending: dict[int, object | None] = {}  # rank -> message that arrived before its turn
        nxt = 0
        for ordinal, _, msg in self._log._decoded(self.topic):
            if (r := rank.get(ordinal)) is None:
                continue  # a dropped repeat of a stamp, or a message without a readable header
            pending[r] = msg
            while nxt in pending:
                m = pending.pop(nxt)
                if m is None:
                    yield None
                else:
                    pts = self._decode(m, context=self.topic)
                    t, lt = float(self.t[nxt]), float(self.log_time[nxt])
                    yield CloudFrame(t, pts, lt, m.header.frame_id)  # type: ignore[attr-defined]
                nxt += 1

    def frames(self) -> Iterator[CloudFrame]:
        """Decoded clouds with receive time and frame id."""
        return (f for f in self.frames_or_none() if f is not None)

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        for f in self.frames():
            yield f.t, f.points

    def load(self) -> list[tuple[float, np.ndarray]]:
        """All clouds at once (mind the memory on long logs)."""
        return list(self)


class FlightLog:
    """A flight log opened by :func:`open_log`: topics, drone ids, odometry arrays and cloud streams."""

    def __init__(self, path: Path, source: LogSource, *, strict: bool = False) -> None:
        self.path, self._src, self.strict = path, source, strict
        self.format: str = source.kind
        self.topics: dict[str, TopicInfo] = dict(sorted(source.topics.items()))
        self.start_time, self.end_time = (x / 1e9 for x in source.time_range)  # log time, s
        self.stamp_shift_ns = 0  # added to every header stamp read (clock alignment across logs)
        self.recv_shift_ns = 0  # added to every receive time read
        self._odom_cache: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, str]]] = {}
        self._odom_failed: dict[str, int] = {}  # messages that did not deserialise, until first warned

    @property
    def duration(self) -> float:
        """Seconds of log time between the first and the last message."""
        return self.end_time - self.start_time

    def drone_ids(self) -> list[int]:
        """Drone ids with at least one ``/quad{i}/...`` topic, ascending."""
        return sorted({i for t in self.topics if (i := drone_id_of(t)) is not None})

    def _require(self, topic: str, msgtype: str) -> str:
        info = self.topics.get(topic)
        if info is None:
            listing = ", ".join(f"{t} [{i.msgtype}]" for t, i in self.topics.items()) or "none"
            raise LogFormatError(f"{self.path}: no topic {topic} ({msgtype}) in this log. Topics: {listing}")
        if info.msgtype.rsplit("/", 1)[-1] != msgtype.rsplit("/", 1)[-1]:
            raise LogFormatError(f"{self.path}: topic {topic} has type {info.msgtype}, expected {msgtype}")
        return topic

    def _known(self, topic: str) -> str:
        """The topic's type, if it can be deserialised; else UnknownMessageTypeError (not corruption)."""
        msgtype = self.topics[topic].msgtype
        if not self._src.knows(msgtype):
            raise UnknownMessageTypeError(
                f"{self.path}: topic {topic} has type {msgtype or '(none given)'}, which this log does not "
                f"define and the built-in type store does not know; register its .msg definition with "
                f"psto_mj.sim2real.schema.register_types({{'{msgtype or 'pkg/msg/Type'}': TEXT}}) or under "
                f"'types:' in a --topics YAML file"
            )
        return msgtype

    def _decoded(self, topic: str, warn: bool = True) -> Iterator[tuple[int, int, object | None]]:
        """(ordinal, log time ns, message or None when it does not deserialise) in storage order."""
        msgtype, failed = self._known(topic), 0
        for i, (log_time, raw) in enumerate(self._src.raw(topic)):
            try:
                msg: object | None = self._src.deserialize(raw, msgtype)
            except Exception:  # noqa: BLE001 -- a damaged payload (no CRC to catch it): skip it
                msg, failed = None, failed + 1
            yield i, log_time, msg
        if failed and warn:
            warnings.warn(
                LogCorruptionWarning(
                    f"{topic}: {failed} message(s) do not deserialise as {msgtype}; skipped"
                ),
                stacklevel=3,
            )

    def messages(self, topic: str) -> Iterator[tuple[int, object]]:
        """(log time ns, deserialised message) of any topic, in storage order."""
        if topic not in self.topics:
            self._require(topic, "any type")
        for _, log_time, msg in self._decoded(topic):
            if msg is not None:
                yield log_time, msg

    def odometry(self, drone: int | str) -> Odometry:
        """Odometry of a topic (a drone id: its default-profile topic) as arrays (see :class:`Odometry`).

        ``nav_msgs/Odometry`` and ``geometry_msgs/PoseStamped`` (motion capture: no twist) are read.
        """
        topic = odom_topic(drone) if isinstance(drone, int) else drone
        info = self.topics.get(topic)
        is_pose = info is not None and info.msgtype.rsplit("/", 1)[-1] == POSE_TYPE.rsplit("/", 1)[-1]
        self._require(topic, POSE_TYPE if is_pose else ODOM_TYPE)
        rows, times, frames = self._odometry_rows(topic, is_pose)
        if not len(rows):
            raise LogFormatError(f"{self.path}: topic {topic} has no readable odometry message")
        a, ts = self._usable_rows(topic, rows.copy(), times.copy())
        ts = ts + np.array([self.stamp_shift_ns, self.recv_shift_ns], np.int64)
        keep = _stamp_order(ts[:, 0], topic)
        a, ts = a[keep], ts[keep]
        return Odometry(
            topic,
            ts[:, 0] / 1e9,
            ts[:, 0],
            ts[:, 1] / 1e9,
            a[:, 0:3],
            a[:, 3:7],
            a[:, 7:10],
            a[:, 10:13],
            *frames,
            has_twist=not is_pose,
        )

    def _odometry_rows(self, topic: str, is_pose: bool) -> tuple[np.ndarray, np.ndarray, tuple[str, str]]:
        """(T, 13) values, (T, 2) stamp / receive ns and (frame_id, child_frame_id) as stored; cached,
        since every check of a log (clocks, extrinsics, the replay) reads the same odometry."""
        if topic not in self._odom_cache:
            self._read_odometry(self._odometry_topics(topic, is_pose))
        if failed := self._odom_failed.pop(topic, 0):
            warnings.warn(
                LogCorruptionWarning(
                    f"{topic}: {failed} message(s) do not deserialise as "
                    f"{self.topics[topic].msgtype}; skipped"
                ),
                stacklevel=4,
            )
        return self._odom_cache[topic]

    def _odometry_topics(self, topic: str, is_pose: bool) -> dict[str, bool]:
        """``topic`` and, where the source reads topics together, every other uncached odometry topic
        (the teammates' are read next anyway: one pass decompresses each chunk once) -> is a pose."""
        want = {topic: is_pose}
        if not self._src.reads_topics_together:
            return want
        kinds = {ODOM_TYPE.rsplit("/", 1)[-1]: False, POSE_TYPE.rsplit("/", 1)[-1]: True}
        for t, info in self.topics.items():
            kind = info.msgtype.rsplit("/", 1)[-1]
            if kind in kinds and t not in self._odom_cache and self._src.knows(info.msgtype):
                want.setdefault(t, kinds[kind])
        return want

    def _read_odometry(self, want: dict[str, bool]) -> None:
        """Decode the odometry of the topics ``want`` (-> is a pose) into the cache in one pass:
        Odometry of a fixed layout as arrays (:mod:`.odometry_cdr`), the rest message by message."""
        types = {t: self._known(t) for t in want}
        raws: dict[str, list[bytes | memoryview]] = {t: [] for t in want}
        log_times: dict[str, list[int]] = {t: [] for t in want}
        cdr = not self._src.ros1
        for topic, log_time, raw in self._src.raw_many(list(want)):
            # A view into a decompressed chunk would keep the whole chunk (clouds too) alive.
            raws[topic].append(bytes(raw) if isinstance(raw, memoryview) else raw)
            log_times[topic].append(log_time)
        for t, is_pose in want.items():
            n = len(raws[t])
            if cdr and not is_pose and types[t] not in getattr(self._src, "ros1_types", ()):
                ok, rows, stamps, named = decode_odometry(raws[t])
            else:
                ok, rows, named = np.zeros(n, bool), np.full((n, 13), np.nan), None
                stamps = np.zeros(n, np.int64)
            slow_ids: dict[int, tuple[str, str]] = {}
            for k in np.flatnonzero(~ok):
                try:
                    m = self._src.deserialize(raws[t][k], types[t])
                except Exception:  # noqa: BLE001 -- a damaged payload (no CRC to catch it): skip it
                    self._odom_failed[t] = self._odom_failed.get(t, 0) + 1
                    continue
                row, stamps[k], ids = _odometry_row(m, is_pose)
                rows[k], ok[k], slow_ids[int(k)] = row, True, ids
                if ids[0] and (named is None or k < named[0]):
                    named = (int(k), ids)
            times = np.stack([stamps, np.array(log_times[t], np.int64).reshape(n)], axis=1)
            frames = named[1] if named is not None else ("", "")
            if named is None and ok.any():  # no frame_id anywhere: the last message's (child) ids
                last = int(np.flatnonzero(ok)[-1])
                frames = slow_ids.get(last) or frame_ids(raws[t][last]) or frames
            self._odom_cache[t] = (rows[ok], times[ok].reshape(-1, 2), frames)

    def _usable_rows(self, topic: str, a: np.ndarray, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drop rows with a non-finite field or a far-from-unit quaternion; normalise the others."""
        finite = np.isfinite(a).all(axis=1)
        norm = np.linalg.norm(np.where(finite[:, None], a[:, 3:7], 1.0), axis=1)
        unit = np.abs(norm - 1.0) <= QUAT_TOLERANCE
        keep = finite & unit
        if not keep.all():
            fields = ("pos", "pos", "pos", "quat", "quat", "quat", "quat", "vel", "vel", "vel")
            fields += ("ang_vel",) * 3
            parts = []
            if (~finite).any():
                bad = sorted({fields[j] for j in np.flatnonzero(~np.isfinite(a[~finite]).all(axis=0))})
                parts.append(f"{int((~finite).sum())} with a non-finite value (in {', '.join(bad)})")
            if (finite & ~unit).any():
                first = float(norm[finite & ~unit][0])
                n_bad = int((finite & ~unit).sum())
                parts.append(
                    f"{n_bad} with a quaternion of norm outside 1 +- {QUAT_TOLERANCE:g} "
                    f"(first |q| = {first:.6g})"
                )
            text = f"{self.path}: {topic}: {' and '.join(parts)} of {len(a)} message(s)"
            if self.strict:
                raise LogFormatError(f"{text} (strict mode: refusing them)")
            warnings.warn(LogValueWarning(f"{text}; dropped"), stacklevel=3)
            a, ts = a[keep], ts[keep]
            if not len(a):
                raise LogFormatError(f"{self.path}: topic {topic} has no usable odometry message ({text})")
        off = np.abs(norm[keep] - 1.0) > 1e-9  # leave unit ones bit-exact; rotations are not 1e-9 sensitive
        a[off, 3:7] /= norm[keep][off, None]
        return a, ts

    def clouds(self, drone: int | str) -> CloudStream:
        """Clouds of a topic (a drone id: its default-profile body-frame cloud), streamed."""
        topic = cloud_topic(drone) if isinstance(drone, int) else drone
        return CloudStream(self, self._require(topic, CLOUD_TYPE), decode_pointcloud2)

    def livox_clouds(self, topic: str = LIVOX_TOPIC) -> CloudStream:
        """Raw Livox scans (``CustomMsg``) as (N, 3) LiDAR-frame points, streamed."""
        return CloudStream(self, self._require(topic, LIVOX_TYPE), decode_livox_custom)


def open_log(path: str | Path, *, strict: bool = False) -> FlightLog:
    """Open a rosbag2 folder, an ``.mcap`` file or a ROS 1 ``.bag``.

    Damage (cut-short file, CRC failure, garbage) is repaired with a warning per kind saying what was
    lost; with ``strict=True`` it raises :class:`LogFormatError` instead. A missing path raises
    FileNotFoundError, anything that is not a log LogFormatError.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    source = folder_source(path) if path.is_dir() else file_source(path)
    for category, text in source.notes:
        if strict and category is not LogWarning:
            raise LogFormatError(f"{text} (strict mode: refusing a damaged log)")
        warnings.warn(category(text), stacklevel=2)
    return FlightLog(path, source, strict=strict)


# ================================================================================================
# CLI
# ================================================================================================


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m psto_mj.sim2real.logio LOG``: summary of a flight log; exit 2 with one line on error."""
    ap = argparse.ArgumentParser(prog="python -m psto_mj.sim2real.logio", description=main.__doc__)
    ap.add_argument("log", help="rosbag2 folder, .mcap file or ROS 1 .bag")
    ap.add_argument("--strict", action="store_true", help="refuse damaged logs instead of recovering")
    args = ap.parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            log = open_log(args.log, strict=args.strict)
        except (LogFormatError, OSError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except Exception as err:  # noqa: BLE001 -- a reader bug still gets one line, not a traceback
            print(
                f"error: {args.log}: unexpected {type(err).__name__}: {err} (please report)", file=sys.stderr
            )
            return 2
    files = [p for p in log.path.rglob("*") if p.is_file()] if log.path.is_dir() else [log.path]
    print(f"log:      {log.path} ({log.format}, {sum(p.stat().st_size for p in files) / 1e6:.2f} MB)")
    print(f"duration: {log.duration:.3f} s of log time ({log.start_time:.3f} .. {log.end_time:.3f})")
    print(f"drones:   {', '.join(map(str, log.drone_ids())) or 'none'}")
    width = max((len(t) for t in log.topics), default=0)
    print("topics:")
    for topic, info in log.topics.items():
        print(f"  {topic:<{width}}  {info.msgtype:<36} {info.count:>8}")
    for w in caught:
        print(f"warning: {w.category.__name__}: {w.message}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
