"""Flight-log reading for the sim-to-real replay (docs/log_schema.md): the public API and the log CLI.

Reading -- :func:`open_log` takes a rosbag2 folder (MCAP or sqlite3 storage), a bare ``.mcap`` file or
a ROS 1 ``.bag`` and returns a :class:`FlightLog` (topics, drone ids, :class:`Odometry` arrays,
:class:`CloudStream` of :class:`CloudFrame`). Damage found while opening (cut-short file, CRC failure,
garbage) is reported with a :class:`LogTruncatedWarning` / :class:`LogCorruptionWarning` per kind (or
raises :class:`LogFormatError` with ``strict=True``). The bytes come from :mod:`.log_sources`: the MCAP
record parser with chunk recovery (rosbags refuses an MCAP without footer and aborts at the first
damaged chunk), and rosbags' AnyReader for sqlite3 and ROS 1 bags.

Times: ``t`` is the header stamp (float64 s; exact ``stamp_ns`` alongside), ``log_time`` the time the
recorder received the message (the replay models delays with it). Each topic is sorted by header stamp
(stable, so ties keep receive order) and a message repeating an earlier stamp is dropped, keeping the
first received; both repairs are reported with a :class:`LogStampWarning`.

Writing -- :class:`LogWriter` lives in :mod:`.log_writer` and is re-exported here, as are the error and
warning classes of :mod:`.schema`.

CLI -- ``python -m psto_mj.sim2real.logio LOG`` prints topics, counts, duration, drone ids and warnings.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .log_sources import LogSource, TopicInfo, file_source, folder_source
from .log_writer import LogWriter
from .pointcloud import decode_livox_custom, decode_pointcloud2
from .schema import (
    CLOUD_TYPE,
    LIVOX_TOPIC,
    LIVOX_TYPE,
    ODOM_TYPE,
    LogCorruptionWarning,
    LogFormatError,
    LogStampWarning,
    LogTruncatedWarning,
    LogWarning,
    cloud_topic,
    drone_id_of,
    odom_topic,
    stamp_to_ns,
)

__all__ = [
    "CloudStream",
    "FlightLog",
    "LogCorruptionWarning",
    "LogFormatError",
    "LogStampWarning",
    "LogTruncatedWarning",
    "LogWarning",
    "LogWriter",
    "Odometry",
    "TopicInfo",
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
    quat: np.ndarray  # (T, 4) orientation, (w, x, y, z)
    vel: np.ndarray  # (T, 3) world-frame velocity (Swarm-LIO2 convention, see schema.py)
    ang_vel: np.ndarray  # (T, 3) twist.angular as recorded
    frame_id: str = ""
    child_frame_id: str = ""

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


class CloudStream:
    """Clouds of one topic in header-stamp order, decoded one at a time while iterating.

    Creating the stream reads every message's stamp once (the points are not kept); iterating reads the
    log again and yields ``(t, points)``. Out-of-order messages are held back only until their turn.
    """

    def __init__(self, log: FlightLog, topic: str, decode: Callable[..., np.ndarray]) -> None:
        self._log, self.topic, self._decode = log, topic, decode
        seen = [(i, stamp_to_ns(m.header.stamp), lt) for i, lt, m in log._decoded(topic) if m is not None]
        arr = np.array(seen, np.int64).reshape(-1, 3)
        keep = _stamp_order(arr[:, 1], topic)
        self._ordinals = arr[keep, 0]
        self.stamp_ns: np.ndarray = arr[keep, 1]
        self.log_time_ns: np.ndarray = arr[keep, 2]
        self.t: np.ndarray = self.stamp_ns / 1e9
        self.log_time: np.ndarray = self.log_time_ns / 1e9

    def __len__(self) -> int:
        return int(self._ordinals.shape[0])

    def frames(self) -> Iterator[CloudFrame]:
        """Decoded clouds with receive time and frame id."""
        rank = {int(o): r for r, o in enumerate(self._ordinals)}
        pending: dict[int, object] = {}  # rank -> message that arrived before its turn
        nxt = 0
        for ordinal, _, msg in self._log._decoded(self.topic, warn=False):
            if (r := rank.get(ordinal)) is None:
                continue  # a dropped repeat of a stamp
            pending[r] = msg
            while nxt in pending:
                m = pending.pop(nxt)
                pts = self._decode(m, context=self.topic)
                yield CloudFrame(float(self.t[nxt]), pts, float(self.log_time[nxt]), m.header.frame_id)  # type: ignore[attr-defined]
                nxt += 1

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        for f in self.frames():
            yield f.t, f.points

    def load(self) -> list[tuple[float, np.ndarray]]:
        """All clouds at once (mind the memory on long logs)."""
        return list(self)


class FlightLog:
    """A flight log opened by :func:`open_log`: topics, drone ids, odometry arrays and cloud streams."""

    def __init__(self, path: Path, source: LogSource) -> None:
        self.path, self._src = path, source
        self.format: str = source.kind
        self.topics: dict[str, TopicInfo] = dict(sorted(source.topics.items()))
        self.start_time, self.end_time = (x / 1e9 for x in source.time_range)  # log time, s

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

    def _decoded(self, topic: str, warn: bool = True) -> Iterator[tuple[int, int, object | None]]:
        """(ordinal, log time ns, message or None when it does not deserialise) in storage order."""
        msgtype, failed = self.topics[topic].msgtype, 0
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

    def odometry(self, drone_id: int) -> Odometry:
        """Odometry of ``/quad{drone_id}/lidar_slam/odom`` as arrays (see :class:`Odometry`)."""
        topic = self._require(odom_topic(drone_id), ODOM_TYPE)
        rows, times, frames = [], [], ("", "")
        for _, log_time, m in self._decoded(topic):
            if m is None:
                continue
            p, q = m.pose.pose.position, m.pose.pose.orientation  # type: ignore[attr-defined]
            v, w = m.twist.twist.linear, m.twist.twist.angular  # type: ignore[attr-defined]
            rows.append((p.x, p.y, p.z, q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z))
            times.append((stamp_to_ns(m.header.stamp), log_time))  # type: ignore[attr-defined]
            frames = frames if frames[0] else (m.header.frame_id, m.child_frame_id)  # type: ignore[attr-defined]
        if not rows:
            raise LogFormatError(f"{self.path}: topic {topic} has no readable odometry message")
        ts = np.array(times, np.int64)
        keep = _stamp_order(ts[:, 0], topic)
        a, ts = np.array(rows, np.float64)[keep], ts[keep]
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
        )

    def clouds(self, drone_id: int) -> CloudStream:
        """Body-frame clouds of ``/quad{drone_id}/cloud_registered_body``, streamed (:class:`CloudStream`)."""
        return CloudStream(self, self._require(cloud_topic(drone_id), CLOUD_TYPE), decode_pointcloud2)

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
    return FlightLog(path, source)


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
