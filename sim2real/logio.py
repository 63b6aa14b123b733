"""Flight-log reading and writing for the sim-to-real replay (SPEC §10).

Reading -- :func:`open_log` takes a rosbag2 folder (MCAP or sqlite3 storage), a bare ``.mcap`` file or
a ROS 1 ``.bag`` and returns a :class:`FlightLog`. MCAP storage is read by the record parser in this
module rather than by rosbags, because rosbags refuses an MCAP without footer and aborts at the first
damaged chunk (SPEC §10). The parser keeps every complete, CRC-valid chunk, skips damaged chunks,
resynchronises on the next valid chunk after unparseable bytes, and reports each loss with a
:class:`LogTruncatedWarning` / :class:`LogCorruptionWarning` (or raises :class:`LogFormatError` with
``strict=True``). Chunks written without a CRC (rosbags' own writer) can only be checked for structure.
sqlite3 bags and ROS 1 bags go through rosbags' AnyReader.

Times: ``t`` is the header stamp (float64 s; exact ``stamp_ns`` alongside), ``log_time`` the time the
recorder received the message (the replay models delays with it). Each topic is sorted by header stamp
(stable, so ties keep receive order) and a message repeating an earlier stamp is dropped, keeping the
first received; both repairs are reported with a :class:`LogStampWarning`.

Writing -- :class:`LogWriter` writes a rosbag2 folder (``metadata.yaml`` + one MCAP file) the way a real
recorder does: chunked, zstd/lz4-compressed, chunk CRCs, ``ros2msg`` schemas, CDR payloads.

CLI -- ``python -m psto_mj.sim2real.logio LOG`` prints topics, counts, duration, drone ids and warnings.
"""

from __future__ import annotations

import argparse
import contextlib
import mmap
import struct
import sys
import warnings
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import NamedTuple

import lz4.frame
import numpy as np
import zstandard
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

from .pointcloud import decode_livox_custom, decode_pointcloud2, encode_livox_custom, encode_pointcloud2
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
    Typestore,
    cloud_topic,
    drone_id_of,
    header_msg,
    make_typestore,
    odom_topic,
    ros2msg_definition,
    seconds_to_ns,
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


class TopicInfo(NamedTuple):
    """Type and message count of one topic."""

    msgtype: str
    count: int


# ================================================================================================
# MCAP record parser (https://mcap.dev/spec): magic, then records of opcode u8, length u64 LE, body.
# ================================================================================================

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 1, 2, 3, 4, 5, 6, 0x0F
_REC = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start/end time, uncompressed size, uncompressed CRC32
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MIN_CHUNK = _CHUNK_HEAD.size + 4 + 8  # + empty compression string + records length


class _Bad(Exception):
    """Internal: bytes that do not form the record they claim to be."""


def _string(buf: bytes | mmap.mmap, pos: int, end: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    if pos + 4 + n > end:
        raise _Bad("string overruns its record")
    try:
        return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n
    except UnicodeDecodeError as err:
        raise _Bad(f"string is not UTF-8 ({err})") from None


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        return lz4.frame.decompress(data)
    raise _Bad(f"unsupported chunk compression {compression!r}")


def _records(buf: bytes, start: int, end: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of back-to-back records that must exactly fill buf[start:end]."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            raise _Bad(f"record header overruns at byte {pos}")
        op, length = _REC.unpack_from(buf, pos)
        if pos + 9 + length > end:
            raise _Bad(f"record (opcode {op:#x}) overruns at byte {pos}")
        yield op, pos + 9, pos + 9 + length
        pos += 9 + length


class _ChunkHead(NamedTuple):
    """Where a chunk's compressed records are and what they must decompress to."""

    crc: int
    data_start: int
    data_size: int
    compression: str
    size: int
    records_end: int = -1  # < 0: all records; else a salvaged prefix of a chunk without CRC


def _definition(buf: bytes | mmap.mmap, op: int, pos: int, end: int) -> tuple[int, int, tuple]:
    """(op, id, (name, encoding, data)) of a Schema or (op, id, (topic, schema id, encoding)) of a Channel."""
    (key,) = _U16.unpack_from(buf, pos)
    if op == OP_SCHEMA:
        name, p = _string(buf, pos + 2, end)
        encoding, p = _string(buf, p, end)
        (n,) = _U32.unpack_from(buf, p)
        if p + 4 + n > end:
            raise _Bad("schema data overruns its record")
        return op, key, (name, encoding, bytes(buf[p + 4 : p + 4 + n]).decode("utf-8", "replace"))
    (schema_id,) = _U16.unpack_from(buf, pos + 2)
    topic, p = _string(buf, pos + 4, end)
    encoding, _ = _string(buf, p, end)
    return op, key, (topic, schema_id, encoding)


def _chunk_head(mm: mmap.mmap, body: int, end: int) -> _ChunkHead | None:
    """The chunk header at ``body`` if it is consistent with the record length, else None."""
    if end - body < _MIN_CHUNK:
        return None
    t0, t1, size, crc = _CHUNK_HEAD.unpack_from(mm, body)
    try:
        compression, p = _string(mm, body + _CHUNK_HEAD.size, end)
    except _Bad:
        return None
    if t0 > t1 or compression not in ("", "zstd", "lz4") or p + 8 > end:
        return None
    (data_size,) = _U64.unpack_from(mm, p)
    return _ChunkHead(crc, p + 8, data_size, compression, size) if p + 8 + data_size == end else None


def _unpack(mm: mmap.mmap, head: _ChunkHead) -> bytes:
    """Decompressed chunk records, checked against the header's size and CRC (when non-zero)."""
    try:
        data = _decompress(
            mm[head.data_start : head.data_start + head.data_size], head.compression, head.size
        )
    except Exception as err:  # the decompressors raise assorted types on damaged input
        raise _Bad(f"does not decompress ({type(err).__name__}: {err})") from None
    if len(data) != head.size:
        raise _Bad(f"decompresses to {len(data)} bytes, its header says {head.size}")
    if head.crc and zlib.crc32(data) != head.crc:
        raise _Bad("CRC mismatch")
    return data


def _chunk_records(mm: mmap.mmap, head: _ChunkHead) -> tuple[list, list[tuple[int, int]], int, str | None]:
    """Definitions, (channel id, log time) of messages, end of the parseable records, and what broke them.

    Raises _Bad when the chunk does not decompress or fails its CRC.
    """
    data = _unpack(mm, head)
    defs, msgs, pos = [], [], 0
    try:
        for op, b, e in _records(data, 0, len(data)):
            if op in (OP_SCHEMA, OP_CHANNEL):
                defs.append(_definition(data, op, b, e))
            elif op == OP_MESSAGE:
                if e - b < _MSG_HEAD.size:
                    raise _Bad(f"message record of {e - b} bytes")
                cid, _, log_time, _ = _MSG_HEAD.unpack_from(data, b)
                msgs.append((cid, log_time))
            pos = e
    except (_Bad, struct.error) as err:
        return defs, msgs, pos, f"its records stop parsing at byte {pos:,} of {len(data):,} ({err})"
    return defs, msgs, pos, None


class _McapFile:
    """One pass over one MCAP file, made at open: definitions, verified chunks and a damage report.

    Chunks are decompressed and CRC-checked here (and once more per iteration, to keep memory flat);
    schemas and channels are taken from anywhere in the file, so a summary section can stand in for
    definitions whose chunk was damaged.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, tuple[str, str, str]] = {}  # id -> (name, encoding, data)
        self.channels: dict[int, tuple[str, int, str]] = {}  # id -> (topic, schema id, message encoding)
        self.units: list[_ChunkHead | tuple[int, int]] = []  # good chunks, or (start, end) of a bare Message
        self.counts: Counter[int] = Counter()
        self.time_range = (2**63, -1)
        self.bad_chunks: list[tuple[int, int, str]] = []  # (offset, bytes, reason)
        self.partial_chunks: list[tuple[int, int, str]] = []  # CRC-less, damaged: (offset, kept msgs, reason)
        self.garbage: list[tuple[int, int]] = []  # unparseable [start, end)
        self.truncated_at: int | None = None  # end of the last good record when the footer is missing
        self.data_end_seen = False
        self.size = path.stat().st_size
        if self.size == 0:
            raise LogFormatError(f"{path}: the file is empty")
        with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            if mm[:8] != MCAP_MAGIC:
                raise LogFormatError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
            self._walk(mm)

    # --- scanning ---------------------------------------------------------------------------------

    def _walk(self, mm: mmap.mmap) -> None:
        pos = good_end = 8
        while pos + 9 <= self.size:
            op, length = _REC.unpack_from(mm, pos)
            end = pos + 9 + length
            if end <= self.size and self._record(mm, op, pos, end):
                if op == OP_FOOTER:
                    return
                pos = good_end = end
                continue
            # Not a record: the cut of a truncated file, or garbage. Resynchronise on a valid chunk.
            nxt = self._resync(mm, pos + 1)
            if nxt is None:
                break
            self.garbage.append((pos, nxt))
            pos = nxt
        self.truncated_at = good_end

    def _resync(self, mm: mmap.mmap, start: int) -> int | None:
        """Offset of the next chunk that parses, decompresses and passes its CRC, if any."""
        q = start
        while (q := mm.find(bytes([OP_CHUNK]), q, self.size - 9 - _MIN_CHUNK)) != -1:
            (length,) = _U64.unpack_from(mm, q + 1)
            if q + 9 + length <= self.size and (head := _chunk_head(mm, q + 9, q + 9 + length)):
                with contextlib.suppress(_Bad):
                    if _chunk_records(mm, head)[3] is None:
                        return q
            q += 1
        return None

    def _record(self, mm: mmap.mmap, op: int, pos: int, end: int) -> bool:
        """Register one top-level record; False when it does not parse as the record it claims to be."""
        body = pos + 9
        try:
            if op in (OP_SCHEMA, OP_CHANNEL):
                self._define(_definition(mm, op, body, end))
            elif op == OP_MESSAGE:
                if end - body < _MSG_HEAD.size:
                    return False
                cid, _, log_time, _ = _MSG_HEAD.unpack_from(mm, body)
                self._count(cid, log_time)
                self.units.append((body, end))
            elif op == OP_CHUNK:
                if (head := _chunk_head(mm, body, end)) is None:
                    return False
                try:
                    defs, msgs, records_end, broken = _chunk_records(mm, head)
                    if broken and head.crc:  # CRC fine but unparseable: a writer bug, trust nothing
                        raise _Bad(broken)
                except _Bad as err:  # structurally a chunk, but its content is damaged: skip it whole
                    self.bad_chunks.append((pos, end - pos, str(err)))
                    return True
                if broken:  # no CRC to judge by: keep the records before the damage
                    self.partial_chunks.append((pos, len(msgs), broken))
                    head = head._replace(records_end=records_end)
                self.units.append(head)
                for d in defs:
                    self._define(d)
                for cid, log_time in msgs:
                    self._count(cid, log_time)
            elif op == OP_DATA_END:
                self.data_end_seen = True
            elif not (OP_HEADER <= op <= OP_DATA_END or op >= 0x80):  # 0x80+: private records, skipped
                return False
        except (_Bad, struct.error):
            return False
        return True

    def _define(self, d: tuple[int, int, tuple]) -> None:
        op, key, value = d
        (self.schemas if op == OP_SCHEMA else self.channels).setdefault(key, value)  # type: ignore[arg-type]

    def _count(self, cid: int, log_time: int) -> None:
        self.counts[cid] += 1
        lo, hi = self.time_range
        self.time_range = (min(lo, log_time), max(hi, log_time))

    # --- reading ------------------------------------------------------------------------------------

    def messages(self, channel_ids: set[int]) -> Iterator[tuple[int, memoryview | bytes]]:
        """(log time ns, CDR payload) of the given channels, in file order."""
        with self.path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            for unit in self.units:
                if isinstance(unit, _ChunkHead):
                    data = _unpack(mm, unit)
                    for op, b, e in _records(
                        data, 0, unit.records_end if unit.records_end >= 0 else len(data)
                    ):
                        if op == OP_MESSAGE:
                            cid, _, log_time, _ = _MSG_HEAD.unpack_from(data, b)
                            if cid in channel_ids:
                                yield log_time, memoryview(data)[b + _MSG_HEAD.size : e]
                else:
                    b, e = unit
                    cid, _, log_time, _ = _MSG_HEAD.unpack_from(mm, b)
                    if cid in channel_ids:
                        yield log_time, bytes(mm[b + _MSG_HEAD.size : e])

    def damage_report(self) -> list[tuple[type[LogWarning], str]]:
        """One (warning class, text) per kind of damage found by the scan."""
        out: list[tuple[type[LogWarning], str]] = []
        chunks = sum(isinstance(u, _ChunkHead) for u in self.units)
        kept = f"{chunks} complete chunk(s), {sum(self.counts.values())} message(s)"
        if self.truncated_at is not None:
            lost = self.size - self.truncated_at
            hi = self.time_range[1]
            upto = f", log time up to {hi / 1e9:.3f} s" if hi >= 0 else ""
            if self.data_end_seen:
                what = "the data section is complete, only the summary index is cut"
            elif lost:
                pct = 100 * lost / self.size
                what = f"dropped the last {lost:,} of {self.size:,} bytes ({pct:.1f} %, an incomplete record)"
            else:
                what = "the cut fell between records, so later chunks may be missing but none is partial"
            text = f"{self.path}: no MCAP footer -- the recording was cut short; {what}; kept {kept}{upto}."
            out.append((LogTruncatedWarning, text))
        if self.bad_chunks:
            off, _, why = self.bad_chunks[0]
            n, nbytes = len(self.bad_chunks), sum(b for _, b, _ in self.bad_chunks)
            text = f"skipped {n} damaged chunk(s), {nbytes:,} bytes (first at byte {off:,}: {why})"
            out.append((LogCorruptionWarning, f"{self.path}: {text}; kept {kept}."))
        for off, n, why in self.partial_chunks:
            text = (
                f"the chunk at byte {off:,} has no CRC and {why}; kept the {n} message(s) before (unverified)"
            )
            out.append((LogCorruptionWarning, f"{self.path}: {text}."))
        if self.garbage:
            n, nbytes = len(self.garbage), sum(e - s for s, e in self.garbage)
            text = (
                f"skipped {n} unparseable region(s), {nbytes:,} bytes (first at byte {self.garbage[0][0]:,})"
            )
            out.append(
                (LogCorruptionWarning, f"{self.path}: {text}, resumed at the next good chunk; kept {kept}.")
            )
        if orphans := sum(n for cid, n in self.counts.items() if cid not in self.channels):
            text = f"{self.path}: dropped {orphans} message(s) whose channel definition was lost."
            out.append((LogCorruptionWarning, text))
        return out


# ================================================================================================
# Message sources: the MCAP parser above, or rosbags' AnyReader for sqlite3 and ROS 1 bags.
# ================================================================================================


class _Source:
    """Raw messages per topic plus the typestore that decodes them."""

    kind: str
    topics: dict[str, TopicInfo]
    time_range: tuple[int, int]  # log time ns, (first, last)
    notes: list[tuple[type[LogWarning], str]]

    def raw(self, topic: str) -> Iterator[tuple[int, memoryview | bytes]]:
        raise NotImplementedError

    def deserialize(self, raw: memoryview | bytes, msgtype: str) -> object:
        raise NotImplementedError


_SCHEMA_STORES: dict[tuple, Typestore] = {}


def _normalize_type(name: str) -> str:
    """'pkg/Type' (ROS 1 style) -> 'pkg/msg/Type'."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


class _McapSource(_Source):
    def __init__(self, files: Sequence[Path], message_compression: bool = False) -> None:
        self.kind = "MCAP"
        self.files = [_McapFile(f) for f in files]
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
        for f, ids in zip(self.files, self.topic_channels.get(topic, []), strict=True):
            if ids:
                for log_time, data in f.messages(ids):
                    yield log_time, zstandard.decompress(data) if self.message_compression else data

    def deserialize(self, raw: memoryview | bytes, msgtype: str) -> object:
        if self.ros1_types and msgtype in self.ros1_types:
            return self.store.deserialize_ros1(raw, msgtype)
        return self.store.deserialize_cdr(raw, msgtype)


class _RosbagsSource(_Source):
    """sqlite3 rosbag2 and ROS 1 bags, through rosbags' AnyReader (which holds no state between reads)."""

    def __init__(self, path: Path, kind: str) -> None:
        from rosbags.highlevel import AnyReader

        self.kind, self.path, self.notes = kind, path, []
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


def _folder_source(path: Path) -> _Source:
    meta_path = path / "metadata.yaml"
    if not meta_path.exists():
        # A recorder that was killed never writes metadata.yaml; the storage files are still usable.
        mcaps, dbs = sorted(path.glob("*.mcap")), sorted(path.glob("*.db3"))
        if mcaps:
            src: _Source = _McapSource(mcaps)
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
        mode = (info.get("compression_mode") or "").lower()
    except Exception as err:  # noqa: BLE001 -- malformed YAML or keys: one clear line
        raise LogFormatError(
            f"{meta_path}: not valid rosbag2 metadata ({type(err).__name__}: {err})"
        ) from err
    if storage != "mcap" or mode == "file":
        return _RosbagsSource(path, f"rosbag2 folder ({storage} storage)")
    if missing := [f.name for f in files if not f.exists()]:
        raise LogFormatError(f"{path}: metadata.yaml lists storage file(s) that are missing: {missing}")
    src = _McapSource(files, message_compression=mode == "message")
    if (listed := info.get("message_count")) and listed > (got := sum(t.count for t in src.topics.values())):
        src.notes.append((LogWarning, f"{path}: metadata.yaml lists {listed} messages, {got} were readable"))
    return src


def _file_source(path: Path) -> _Source:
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

    def __init__(self, path: Path, source: _Source) -> None:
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
    source = _folder_source(path) if path.is_dir() else _file_source(path)
    for category, text in source.notes:
        if strict and category is not LogWarning:
            raise LogFormatError(f"{text} (strict mode: refusing a damaged log)")
        warnings.warn(category(text), stacklevel=2)
    return FlightLog(path, source)


# ================================================================================================
# Writer
# ================================================================================================

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


@dataclass
class _Channel:
    cid: int
    msgtype: str
    count: int = 0


class LogWriter:
    """Writes a rosbag2 folder (``metadata.yaml`` + ``<name>_0.mcap``), or a bare file if path ends in .mcap.

    The MCAP is chunked (``chunk_size`` uncompressed bytes per chunk), compressed and CRC-checked, with
    ``ros2msg`` schemas and CDR payloads from the shared typestore. Times are float seconds; ``log_time``
    (receive time) defaults to the header stamp ``t``.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        bare = self.path.suffix == ".mcap"
        if not overwrite and self.path.exists() and (bare or any(self.path.iterdir())):
            raise FileExistsError(f"{self.path} exists; pass overwrite=True to replace it")
        if not bare:
            self.path.mkdir(parents=True, exist_ok=True)
            (self.path / "metadata.yaml").unlink(missing_ok=True)
        self.mcap_path = self.path if bare else self.path / f"{self.path.name}_0.mcap"
        self._store = make_typestore()
        self._fh = self.mcap_path.open("wb")
        self._mcap = McapWriter(
            self._fh, chunk_size=chunk_size, compression=_COMPRESSION[compression], enable_crcs=True
        )
        self._mcap.start(profile="ros2", library="psto_mj.sim2real.logio")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._closed = False

    def write_message(self, topic: str, msgtype: str, msg: object, log_time_ns: int) -> None:
        """Serialise ``msg`` (a typestore message of ``msgtype``) to CDR and append it."""
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        if not 0 <= log_time_ns < 2**64:
            raise ValueError(f"log time {log_time_ns} ns is outside MCAP's unsigned 64-bit range")
        ch = self._channels.get(topic)
        if ch is None:
            if msgtype not in self._schemas:
                text = ros2msg_definition(msgtype, self._store).encode()
                self._schemas[msgtype] = self._mcap.register_schema(
                    name=msgtype, encoding="ros2msg", data=text
                )
            cid = self._mcap.register_channel(
                topic=topic,
                message_encoding="cdr",
                schema_id=self._schemas[msgtype],
                metadata={"offered_qos_profiles": ""},
            )
            ch = self._channels[topic] = _Channel(cid, msgtype)
        elif ch.msgtype != msgtype:
            raise ValueError(f"topic {topic} already carries {ch.msgtype}, not {msgtype}")
        data = bytes(self._store.serialize_cdr(msg, msgtype))
        self._mcap.add_message(
            ch.cid, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=ch.count
        )
        ch.count += 1
        self._first_ns = log_time_ns if self._first_ns is None else min(self._first_ns, log_time_ns)
        self._last_ns = log_time_ns if self._last_ns is None else max(self._last_ns, log_time_ns)

    def write_odometry(
        self,
        drone_id: int,
        t: float | np.ndarray,
        pos: np.ndarray,
        quat_wxyz: np.ndarray,
        vel_world: np.ndarray,
        ang_vel: np.ndarray | None = None,
        log_time: float | np.ndarray | None = None,
        *,
        frame_id: str = "world",
        child_frame_id: str | None = None,
    ) -> None:
        """One sample (t scalar, vectors (3,) / (4,)) or a batch (t (T,), arrays (T, 3) / (T, 4))."""
        ts = np.atleast_1d(np.asarray(t, np.float64))
        n = ts.shape[0]
        p, q = np.asarray(pos, np.float64).reshape(n, 3), np.asarray(quat_wxyz, np.float64).reshape(n, 4)
        v = np.asarray(vel_world, np.float64).reshape(n, 3)
        w = np.zeros((n, 3)) if ang_vel is None else np.asarray(ang_vel, np.float64).reshape(n, 3)
        lts = ts if log_time is None else np.atleast_1d(np.asarray(log_time, np.float64)).reshape(n)
        T, S = self._store.types, ODOM_TYPE
        vec = T["geometry_msgs/msg/Vector3"]
        for i in range(n):
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](*p[i].tolist()),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    *q[i, [1, 2, 3, 0]].tolist()
                ),  # ROS order x y z w
            )
            msg = T[S](
                header=header_msg(seconds_to_ns(ts[i]), frame_id, self._store),
                child_frame_id=child_frame_id if child_frame_id is not None else f"quad{drone_id}",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=vec(*v[i].tolist()), angular=vec(*w[i].tolist())
                    ),
                    covariance=np.zeros(36),
                ),
            )
            self.write_message(odom_topic(drone_id), S, msg, seconds_to_ns(lts[i]))

    def write_cloud(
        self,
        drone_id: int,
        t: float,
        points_body: np.ndarray,
        log_time: float | None = None,
        extra_fields: dict[str, np.ndarray] | None = None,
        *,
        frame_id: str | None = None,
    ) -> None:
        """One body-frame cloud, (N, 3) -> PointCloud2 (float32 x y z + optional extra fields)."""
        fid = frame_id if frame_id is not None else f"quad{drone_id}"
        msg = encode_pointcloud2(points_body, seconds_to_ns(t), fid, extra_fields, store=self._store)
        self.write_message(
            cloud_topic(drone_id), CLOUD_TYPE, msg, seconds_to_ns(t if log_time is None else log_time)
        )

    def write_livox(
        self,
        t: float,
        points: np.ndarray,
        log_time: float | None = None,
        *,
        topic: str = LIVOX_TOPIC,
        **point_fields: np.ndarray,
    ) -> None:
        """One raw Livox scan; ``point_fields`` may give offset_time, reflectivity, tag, line (N,) arrays."""
        msg = encode_livox_custom(points, seconds_to_ns(t), store=self._store, **point_fields)
        self.write_message(topic, LIVOX_TYPE, msg, seconds_to_ns(t if log_time is None else log_time))

    def close(self) -> None:
        """Finish the MCAP (last chunk, summary, footer) and write metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._mcap.finish()
        self._fh.close()
        if self.mcap_path != self.path:
            self._write_metadata()

    def _write_metadata(self) -> None:
        t0, t1 = self._first_ns or 0, self._last_ns or 0
        total = sum(c.count for c in self._channels.values())

        def span() -> dict:  # fresh dicts each time, or the YAML dumper writes &id anchors
            return {"starting_time": {"nanoseconds_since_epoch": t0}, "duration": {"nanoseconds": t1 - t0}}

        info = {
            "version": 5,  # the rosbag2 metadata version of ROS 2 Humble
            "storage_identifier": "mcap",
            "relative_file_paths": [self.mcap_path.name],
            **span(),
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": topic,
                        "type": c.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": "",
                    },
                    "message_count": c.count,
                }
                for topic, c in self._channels.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": self.mcap_path.name, **span(), "message_count": total}],
        }
        out = StringIO()
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        yaml.dump({"rosbag2_bagfile_information": info}, out)
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(out.getvalue())
        tmp.replace(self.path / "metadata.yaml")  # atomic: a reader never sees half a metadata file

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()  # also on error: what was recorded so far stays readable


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
