"""Where a flight log's raw messages come from: one source per storage format.

:func:`folder_source` (a rosbag2 folder) and :func:`file_source` (a bare ``.mcap``, ``.bag`` or
``.db3`` file) pick a :class:`LogSource`: topics with :class:`TopicInfo`, the log-time range, raw
payloads per topic, the typestore that decodes them, and ``notes`` -- one (warning class, text) per
kind of damage, which :func:`~psto_mj.sim2real.logio.open_log` turns into warnings or, with
``strict=True``, errors. Nothing here warns or decodes messages into arrays; that is
:mod:`psto_mj.sim2real.logio`. MCAP storage is read by :class:`~psto_mj.sim2real.mcap_reader.McapFile`
(damage-tolerant), sqlite3 bags and ROS 1 bags by rosbags' AnyReader.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from numbers import Integral
from pathlib import Path
from typing import NamedTuple

import zstandard
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

from .mcap_reader import MCAP_MAGIC, McapFile
from .schema import (
    LogCorruptionWarning,
    LogFormatError,
    LogTruncatedWarning,
    LogWarning,
    Typestore,
    known_type,
    make_typestore,
)

_STAMP_CDR = {0: struct.Struct(">iI"), 1: struct.Struct("<iI")}  # by the CDR encapsulation's endianness
_STAMP_ROS1 = struct.Struct("<4xII")  # uint32 seq, then the stamp
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


class TopicInfo(NamedTuple):
    """Type and message count of one topic."""

    msgtype: str
    count: int


class LogSource:
    """Raw messages per topic plus the typestore that decodes them."""

    kind: str
    topics: dict[str, TopicInfo]
    time_range: tuple[int, int]  # log time ns, (first, last)
    notes: list[tuple[type[LogWarning], str]]

    def raw(self, topic: str) -> Iterator[tuple[int, memoryview | bytes]]:
        raise NotImplementedError

    def raw_many(self, topics: Sequence[str]) -> Iterator[tuple[str, int, memoryview | bytes]]:
        """(topic, log time ns, payload) of several topics; each topic's messages in :meth:`raw` order."""
        for topic in topics:
            for log_time, data in self.raw(topic):
                yield topic, log_time, data

    def heads(self, topic: str) -> Iterator[tuple[int, memoryview | bytes]]:
        """(log time ns, payload or a prefix of it holding the header stamp), in :meth:`raw` order."""
        return self.raw(topic)

    store: Typestore
    ros1: bool = False  # ROS 1 serialisation (else CDR)
    reads_topics_together: bool = False  # raw_many() is one pass (cheaper than a pass per topic)

    def deserialize(self, raw: memoryview | bytes, msgtype: str) -> object:
        raise NotImplementedError

    def knows(self, msgtype: str) -> bool:
        """Whether messages of ``msgtype`` can be deserialised (the log or the type store defines it)."""
        return known_type(msgtype, self.store)

    def header_stamp_ns(self, raw: memoryview | bytes, msgtype: str) -> int:
        """Header stamp of a message whose first field is a ``std_msgs/Header``, read from the raw bytes
        (no deserialisation: indexing a log of large clouds must not decode every cloud)."""
        ros1 = self.ros1 or msgtype in getattr(self, "ros1_types", ())
        if ros1:
            sec, nanosec = _STAMP_ROS1.unpack_from(raw, 0)
        else:
            sec, nanosec = _STAMP_CDR[raw[1] & 1].unpack_from(raw, 4)
        if nanosec >= 1_000_000_000:
            raise ValueError(f"nanosec {nanosec} out of range")
        return int(sec) * 1_000_000_000 + int(nanosec)


_SCHEMA_STORES: dict[tuple, Typestore] = {}


def _normalize_type(name: str) -> str:
    """'pkg/Type' (ROS 1 style) -> 'pkg/msg/Type'."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


class _McapSource(LogSource):
    reads_topics_together = True

    def __init__(self, files: Sequence[Path], message_compression: bool = False) -> None:
        self.kind = "MCAP"
        self.files = [McapFile(f) for f in files]
        self.message_compression = message_compression  # rosbag2 compression_mode 'message' (zstd)
        self.notes = [n for f in self.files for n in f.damage_report()]
        self.topic_channels: dict[str, list[set[int]]] = {}
        counts: Counter[str] = Counter()
        types: dict[str, str] = {}
        schemas: dict[str, tuple[str, str]] = {}
        self.ros1_types: set[str] = set()  # MCAP from ROS 1 (profile ros1) carries ROS 1 serialisation
        for i, f in enumerate(self.files):
            for cid, (topic, sid, encoding) in f.channels.items():
                name = _normalize_type(f.schemas[sid][0]) if sid in f.schemas else "<unknown>"
                if types.setdefault(topic, name) != name:
                    self.notes.append(
                        (
                            LogCorruptionWarning,
                            f"{f.path}: topic {topic} has types {types[topic]} "
                            f"and {name}; kept only the first",
                        )
                    )
                    continue
                self.topic_channels.setdefault(topic, [set() for _ in self.files])[i].add(cid)
                if encoding == "ros1":
                    self.ros1_types.add(name)
                counts[topic] += f.counts[cid]
                if sid in f.schemas:
                    schemas.setdefault(name, f.schemas[sid][1:])
        self.topics = {t: TopicInfo(types[t], counts[t]) for t in self.topic_channels}
        ranges = [f.time_range for f in self.files if f.time_range[1] >= 0]
        self.time_range = (min(r[0] for r in ranges), max(r[1] for r in ranges)) if ranges else (0, 0)
        self.store = self._typestore(schemas, set(types.values()))

    def _typestore(self, schemas: dict[str, tuple[str, str]], needed: set[str]) -> Typestore:
        """Types from the file's own schemas (what the recorder used); the built-in store as fallback."""
        if not all(schemas.get(t, ("", ""))[0] in ("ros2msg", "ros1msg") for t in needed):
            return make_typestore()
        key = tuple(sorted((name, text) for name, (_, text) in schemas.items()))
        if (store := _SCHEMA_STORES.get(key)) is None:
            try:
                typs: dict = {}
                for name, text in key:
                    typs.update(get_types_from_msg(text, name))
                store = get_typestore(Stores.EMPTY)
                store.register(typs)
            except Exception as err:  # noqa: BLE001 -- any parse problem: fall back, and say so
                self.notes.append(
                    (LogWarning, f"schemas in the log do not parse ({err}); using ROS 2 Humble types")
                )
                return make_typestore()
            _SCHEMA_STORES[key] = store  # building a store compiles code: once per distinct schema set
        return store

    def raw(self, topic: str) -> Iterator[tuple[int, memoryview | bytes]]:
        for _, log_time, data in self.raw_many([topic]):
            yield log_time, data

    def raw_many(self, topics: Sequence[str]) -> Iterator[tuple[str, int, memoryview | bytes]]:
        """One pass over each file for all ``topics`` (each chunk is decompressed once, not per topic)."""
        for i, f in enumerate(self.files):
            owner = {cid: t for t in topics if t in self.topic_channels for cid in self.topic_channels[t][i]}
            if owner:
                for cid, log_time, data in f.channel_messages(set(owner)):
                    yield owner[cid], log_time, self._payload(data)

    def _payload(self, data: memoryview | bytes) -> memoryview | bytes:
        # Per message by its magic: metadata.yaml can claim compression that was not applied
        # (a CDR payload starts 00 0x, never with the zstd magic).
        if self.message_compression and bytes(data[:4]) == ZSTD_MAGIC:
            try:
                return zstandard.decompress(data)
            except zstandard.ZstdError:
                return b""  # a damaged compressed payload: it fails to deserialise, counted there
        return data

    def heads(self, topic: str) -> Iterator[tuple[int, memoryview | bytes]]:
        if self.message_compression:  # the stamp is inside the compressed payload
            return self.raw(topic)
        return (
            item
            for f, ids in zip(self.files, self.topic_channels.get(topic, []), strict=True)
            if ids
            for item in f.heads(ids)
        )

    def check_message_compression(self, meta_path: Path) -> None:
        """Note (once) when metadata.yaml says messages are zstd-compressed but they are not."""
        for f in self.files:
            for _, data in f.messages(set(f.channels)):
                if bytes(data[:4]) != ZSTD_MAGIC:
                    self.notes.append(
                        (
                            LogWarning,
                            f"{meta_path}: compression_mode is 'message' but the messages are not "
                            f"zstd-compressed; read as uncompressed",
                        )
                    )
                return  # the first message decides the note; raw() still checks every message

    def deserialize(self, raw: memoryview | bytes, msgtype: str) -> object:
        if self.ros1_types and msgtype in self.ros1_types:
            return self.store.deserialize_ros1(raw, msgtype)
        return self.store.deserialize_cdr(raw, msgtype)


class _RosbagsSource(LogSource):
    """sqlite3 rosbag2 and ROS 1 bags, through rosbags' AnyReader (which holds no state between reads)."""

    def __init__(self, path: Path, kind: str) -> None:
        from rosbags.highlevel import AnyReader

        self.kind, self.path, self.notes = kind, path, []
        self.ros1 = False
        self._reader = lambda: AnyReader([path], default_typestore=make_typestore())
        try:
            with self._reader() as reader:
                self.topics = {n: TopicInfo(i.msgtype or "", i.msgcount) for n, i in reader.topics.items()}
                self.time_range = (reader.start_time, max(reader.start_time, reader.end_time - 1))
                self.store, self.ros1 = reader.typestore, not reader.is2  # the store outlives the reader
        except Exception as err:  # noqa: BLE001 -- rosbags raises many types; the user needs one line
            raise LogFormatError(f"{path}: rosbags cannot read this {kind}: {err}") from err

    def raw(self, topic: str) -> Iterator[tuple[int, memoryview | bytes]]:
        try:
            with self._reader() as reader:
                conns = [c for c in reader.connections if c.topic == topic]
                for _, log_time, data in reader.messages(conns):
                    yield log_time, data
        except Exception as err:  # noqa: BLE001
            raise LogFormatError(f"{self.path}: reading {topic} failed: {err}") from err

    def deserialize(self, raw: memoryview | bytes, msgtype: str) -> object:
        return (
            self.store.deserialize_ros1(raw, msgtype)
            if self.ros1
            else self.store.deserialize_cdr(raw, msgtype)
        )


def folder_source(path: Path) -> LogSource:
    meta_path = path / "metadata.yaml"
    if not meta_path.exists():
        # A recorder that was killed never writes metadata.yaml; the storage files are still usable.
        mcaps, dbs = sorted(path.glob("*.mcap")), sorted(path.glob("*.db3"))
        if mcaps:
            src: LogSource = _McapSource(mcaps)
            src.notes.insert(
                0,
                (
                    LogTruncatedWarning,
                    f"{path}: no metadata.yaml (the recorder did not close "
                    f"the bag?); reading {', '.join(m.name for m in mcaps)} directly",
                ),
            )
            return src
        if len(dbs) == 1:
            return _RosbagsSource(dbs[0], "sqlite3 rosbag2 file")
        raise LogFormatError(f"{path}: not a rosbag2 folder (no metadata.yaml, .mcap or .db3 file in it)")
    try:
        info = YAML(typ="safe").load(meta_path.read_text())["rosbag2_bagfile_information"]
        storage = info["storage_identifier"]
        files = [path / Path(p).name for p in info["relative_file_paths"]]
        mode = str(info.get("compression_mode") or "").lower()
        listed = info.get("message_count")
    except Exception as err:  # noqa: BLE001 -- malformed YAML or keys: one clear line
        raise LogFormatError(
            f"{meta_path}: not valid rosbag2 metadata ({type(err).__name__}: {err})"
        ) from err
    if mode not in ("", "none", "file", "message"):
        raise LogFormatError(
            f"{meta_path}: compression_mode {mode!r} is not one of '', 'none', 'file', 'message'"
        )
    if storage != "mcap" or mode == "file":
        return _RosbagsSource(path, f"rosbag2 folder ({storage} storage)")
    if missing := [f.name for f in files if not f.exists()]:
        raise LogFormatError(f"{path}: metadata.yaml lists storage file(s) that are missing: {missing}")
    src = _McapSource(files, message_compression=mode == "message")
    if src.message_compression:
        src.check_message_compression(meta_path)
    got = sum(t.count for t in src.topics.values())
    if listed is not None and (not isinstance(listed, Integral) or isinstance(listed, bool) or listed < 0):
        # The count is informational (the storage files are the truth): say so and go on.
        src.notes.append((LogWarning, f"{meta_path}: message_count {listed!r} is not a count; ignored"))
    elif listed and listed > got:
        src.notes.append((LogWarning, f"{path}: metadata.yaml lists {listed} messages, {got} were readable"))
    return src


def file_source(path: Path) -> LogSource:
    with path.open("rb") as fh:
        head = fh.read(16)
    if not head:
        raise LogFormatError(f"{path}: the file is empty")
    if head.startswith(MCAP_MAGIC):
        return _McapSource([path])
    if head.startswith(b"#ROSBAG V2.0"):
        if path.suffix != ".bag":  # rosbags picks ROS 1 vs ROS 2 by the suffix
            raise LogFormatError(f"{path}: this is a ROS 1 bag; rename it to end in .bag")
        return _RosbagsSource(path, "ROS 1 bag")
    if head.startswith(b"SQLite format 3\0"):
        if path.suffix != ".db3":
            raise LogFormatError(f"{path}: this is an sqlite3 rosbag2 file; rename it to end in .db3")
        return _RosbagsSource(path, "sqlite3 rosbag2 file")
    raise LogFormatError(
        f"{path}: not a flight log (expected a rosbag2 folder, an .mcap file or a ROS 1 .bag; "
        f"the file starts with {head[:8]!r})"
    )
