"""A tolerant MCAP record parser: every complete, CRC-valid chunk of a possibly damaged file.

rosbags refuses an MCAP without footer and aborts at the first damaged chunk; :class:`McapFile`
keeps every complete, CRC-valid chunk, skips damaged chunks, resynchronises on the next valid
chunk after unparseable bytes, and reports each loss as a
:class:`~psto_mj.sim2real.schema.LogTruncatedWarning` / :class:`~psto_mj.sim2real.schema.LogCorruptionWarning`
note. Chunks written without a CRC (rosbags' own writer) can only be checked for structure.
"""

from __future__ import annotations

import contextlib
import mmap
import struct
from array import array
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import lz4.frame
import zstandard
from zlib_ng.zlib_ng import crc32  # zlib's polynomial (MCAP's), about 4x faster than zlib's

from .schema import (
    LogCorruptionWarning,
    LogFormatError,
    LogTruncatedWarning,
    LogWarning,
)

# MCAP record parser (https://mcap.dev/spec): magic, then records of opcode u8, length u64 LE, body.
# ================================================================================================

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 1, 2, 3, 4, 5, 6, 0x0F
_REC = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start/end time, uncompressed size, uncompressed CRC32
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MIN_CHUNK = _CHUNK_HEAD.size + 4 + 8  # + empty compression string + records length
HEAD_BYTES = 12  # payload prefix kept per message at open: CDR encapsulation + stamp, or ROS 1 seq + stamp
SMALL_MESSAGE = 16 << 10  # payloads up to this (odometry, tf) are kept whole at open, within the budget
SMALL_BUDGET = 64 << 20  # bytes of small payloads kept per file; beyond, they are read from the chunks


class _Bad(Exception):
    """Internal: bytes that do not form the record they claim to be."""


def _string(buf: bytes | memoryview | mmap.mmap, pos: int, end: int) -> tuple[str, int]:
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


def _records(buf: bytes | memoryview, start: int, end: int) -> Iterator[tuple[int, int, int]]:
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


def _definition(buf: bytes | memoryview | mmap.mmap, op: int, pos: int, end: int) -> tuple[int, int, tuple]:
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


def _unpack(mm: mmap.mmap, head: _ChunkHead, check_crc: bool = True) -> bytes:
    """Decompressed chunk records, checked against the header's size and CRC (when non-zero and asked)."""
    try:
        data = _decompress(
            mm[head.data_start : head.data_start + head.data_size], head.compression, head.size
        )
    except Exception as err:  # the decompressors raise assorted types on damaged input
        raise _Bad(f"does not decompress ({type(err).__name__}: {err})") from None
    if len(data) != head.size:
        raise _Bad(f"decompresses to {len(data)} bytes, its header says {head.size}")
    if check_crc and head.crc and crc32(data) != head.crc:
        raise _Bad("CRC mismatch")
    return data


@contextlib.contextmanager
def _checked_records(
    mm: mmap.mmap, head: _ChunkHead, crc_ok: bool | None = None
) -> Iterator[bytes | memoryview]:
    """:func:`_unpack`'s checked records; an uncompressed chunk as a view of the file, not a copy (the
    scan reads each once), released on leaving so the file can close. ``crc_ok``: the verdict of
    :func:`_uncompressed_crcs`, when it has one."""
    if head.compression:
        yield _unpack(mm, head)
        return
    if head.data_size != head.size:
        raise _Bad(f"decompresses to {head.data_size} bytes, its header says {head.size}")
    with memoryview(mm)[head.data_start : head.data_start + head.data_size] as view:
        if crc_ok is None:
            crc_ok = not head.crc or crc32(view) == head.crc
        if not crc_ok:
            raise _Bad("CRC mismatch")
        yield view


def _uncompressed_crcs(mm: mmap.mmap, size: int) -> dict[int, bool]:
    """Whether each uncompressed chunk with a CRC passes it, by the offset of its body, for the
    unbroken run of records from the file's start. Checked on two threads before the scan (the
    check releases the GIL; on a log of large clouds it is most of what opening costs)."""
    heads, pos = {}, 8
    while pos + 9 <= size:
        op, length = _REC.unpack_from(mm, pos)
        end = pos + 9 + length
        if end > size or op == OP_FOOTER:
            break
        head = _chunk_head(mm, pos + 9, end) if op == OP_CHUNK else None
        if head is not None and not head.compression and head.crc and head.data_size == head.size:
            heads[pos + 9] = head
        pos = end

    def check(head: _ChunkHead) -> bool:
        with memoryview(mm)[head.data_start : head.data_start + head.data_size] as view:
            return crc32(view) == head.crc

    if len(heads) < 2:
        return {}
    with ThreadPoolExecutor(2, thread_name_prefix="mcap-crc") as pool:
        return dict(zip(heads, pool.map(check, heads.values())))


def _kept(buf: bytes | memoryview | mmap.mmap, start: int, end: int) -> bytes:
    """What the open scan keeps of the payload buf[start:end]: all of a small one, else its head."""
    return bytes(buf[start : end if end - start <= SMALL_MESSAGE else start + HEAD_BYTES])


def _chunk_records(
    mm: mmap.mmap, head: _ChunkHead, crc_ok: bool | None = None
) -> tuple[list, list[tuple[int, int, bytes, int]], int, str | None]:
    """Definitions, (channel id, log time, kept payload, payload size) of messages, end of the parseable
    records, and what broke them.

    Raises _Bad when the chunk does not decompress or fails its CRC.
    """
    with _checked_records(mm, head, crc_ok) as data:
        return _parse_records(data)


def _parse_records(
    data: bytes | memoryview,
) -> tuple[list, list[tuple[int, int, bytes, int]], int, str | None]:
    """:func:`_chunk_records` of decompressed, checked records."""
    defs, msgs, pos = [], [], 0
    try:
        for op, b, e in _records(data, 0, len(data)):
            if op in (OP_SCHEMA, OP_CHANNEL):
                defs.append(_definition(data, op, b, e))
            elif op == OP_MESSAGE:
                if e - b < _MSG_HEAD.size:
                    raise _Bad(f"message record of {e - b} bytes")
                cid, _, log_time, _ = _MSG_HEAD.unpack_from(data, b)
                msgs.append((cid, log_time, _kept(data, b + _MSG_HEAD.size, e), e - b - _MSG_HEAD.size))
            pos = e
    except (_Bad, struct.error) as err:
        return defs, msgs, pos, f"its records stop parsing at byte {pos:,} of {len(data):,} ({err})"
    return defs, msgs, pos, None


class _MessageIndex:
    """Every message the open scan accepted, in file order: channel id, log time, the payload's head and,
    within :data:`SMALL_BUDGET`, whole small payloads -- so indexing a log and reading its odometry need
    not decompress the chunks again. Memory: 23 bytes per message plus the bounded budget."""

    def __init__(self) -> None:
        self.cids, self.times, self.head_lens = array("H"), array("Q"), array("B")
        self.heads_buf = bytearray()  # HEAD_BYTES per message, zero-padded
        self.small: list[bytes] | None = []  # whole payloads, per message (b"" where not kept)
        self.small_bytes = 0
        self.partial: set[int] = set()  # channels with a payload not kept

    def add(self, cid: int, log_time: int, kept: bytes, size: int) -> None:
        self.cids.append(cid)
        self.times.append(log_time)
        self.head_lens.append(min(len(kept), HEAD_BYTES))
        self.heads_buf += kept[:HEAD_BYTES].ljust(HEAD_BYTES, b"\0")
        whole = len(kept) == size
        if self.small is not None and whole and self.small_bytes + size <= SMALL_BUDGET:
            self.small.append(kept)
            self.small_bytes += size
        elif self.small is not None and whole:
            self.small = None  # over budget: keep nothing, rather than a part (reads would still decompress)
        else:
            self.partial.add(cid)
            if self.small is not None:
                self.small.append(b"")

    def heads(self, channel_ids: set[int]) -> Iterator[tuple[int, bytes]]:
        for k, cid in enumerate(self.cids):
            if cid in channel_ids:
                at = k * HEAD_BYTES
                yield self.times[k], bytes(self.heads_buf[at : at + self.head_lens[k]])

    def holds(self, channel_ids: set[int]) -> bool:
        """Whether every payload of these channels was kept whole."""
        return self.small is not None and self.partial.isdisjoint(channel_ids)

    def payloads(self, channel_ids: set[int]) -> Iterator[tuple[int, int, bytes]]:
        assert self.small is not None
        for k, cid in enumerate(self.cids):
            if cid in channel_ids:
                yield cid, self.times[k], self.small[k]


_AHEAD: ThreadPoolExecutor | None = None


def _decompressed_ahead(
    mm: mmap.mmap, units: list[_ChunkHead | tuple[int, int]]
) -> Iterator[tuple[_ChunkHead | tuple[int, int], bytes | None]]:
    """Each unit with its decompressed records (None for uncompressed ones), the next compressed
    chunk decompressing on a thread while the caller works on this one (zstd and lz4 release the
    GIL: a replay of compressed clouds overlaps decompression with its own computing)."""
    global _AHEAD
    if _AHEAD is None:
        _AHEAD = ThreadPoolExecutor(1, thread_name_prefix="mcap-decompress")

    def start(k: int) -> Future | None:
        u = units[k] if k < len(units) else None
        if isinstance(u, _ChunkHead) and u.compression:
            return _AHEAD.submit(_unpack, mm, u, False)  # checked once, when the file was opened
        return None

    pending = start(0)
    for k, unit in enumerate(units):
        current, pending = pending, start(k + 1)
        yield unit, current.result() if current is not None else None


class McapFile:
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
        self.unit_channels: list[frozenset[int]] = []  # channel ids of each unit's messages
        self.counts: Counter[int] = Counter()
        self.index = _MessageIndex()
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
            self._crc_ok = _uncompressed_crcs(mm, self.size)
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
                start = body + _MSG_HEAD.size
                self._count(cid, log_time, _kept(mm, start, end), end - start)
                self.units.append((body, end))
                self.unit_channels.append(frozenset([cid]))
            elif op == OP_CHUNK:
                if (head := _chunk_head(mm, body, end)) is None:
                    return False
                try:
                    defs, msgs, records_end, broken = _chunk_records(mm, head, self._crc_ok.get(body))
                    if broken and head.crc:  # CRC fine but unparseable: a writer bug, trust nothing
                        raise _Bad(broken)
                except _Bad as err:  # structurally a chunk, but its content is damaged: skip it whole
                    self.bad_chunks.append((pos, end - pos, str(err)))
                    return True
                if broken:  # no CRC to judge by: keep the records before the damage
                    self.partial_chunks.append((pos, len(msgs), broken))
                    head = head._replace(records_end=records_end)
                self.units.append(head)
                self.unit_channels.append(frozenset(m[0] for m in msgs))
                for d in defs:
                    self._define(d)
                for cid, log_time, kept, size in msgs:
                    self._count(cid, log_time, kept, size)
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

    def _count(self, cid: int, log_time: int, kept: bytes, size: int) -> None:
        self.counts[cid] += 1
        lo, hi = self.time_range
        self.time_range = (min(lo, log_time), max(hi, log_time))
        self.index.add(cid, log_time, kept, size)

    # --- reading ------------------------------------------------------------------------------------

    def messages(self, channel_ids: set[int]) -> Iterator[tuple[int, memoryview | bytes]]:
        """(log time ns, CDR payload) of the given channels, in file order."""
        for _, log_time, data in self.channel_messages(channel_ids):
            yield log_time, data

    def heads(self, channel_ids: set[int]) -> Iterator[tuple[int, bytes]]:
        """(log time ns, first HEAD_BYTES of the payload) of the given channels, as :meth:`messages`
        orders them -- from the open scan, without reading the file again."""
        return self.index.heads(channel_ids)

    def channel_messages(self, channel_ids: set[int]) -> Iterator[tuple[int, int, memoryview | bytes]]:
        """(channel id, log time ns, CDR payload) of the given channels, in file order."""
        if self.index.holds(channel_ids):  # small messages kept at open: no chunk to decompress
            yield from self.index.payloads(channel_ids)
            return
        # Not closed here: uncompressed payloads are views of the mapping (a 130k-point cloud is 3 MB
        # not copied), which the caller may still hold; it is unmapped when the last view is gone.
        with self.path.open("rb") as fh:
            mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        whole = memoryview(mm)
        wanted = [
            u
            for u, present in zip(self.units, self.unit_channels, strict=True)
            if not present.isdisjoint(channel_ids)
        ]  # decompressing a chunk of other topics' messages is the cost of reading: skip those
        for unit, data in _decompressed_ahead(mm, wanted):
            if isinstance(unit, _ChunkHead):
                base, view = (0, memoryview(data)) if unit.compression else (unit.data_start, whole)
                end = base + (unit.records_end if unit.records_end >= 0 else unit.size)
                for op, b, e in _records(view, base, end):
                    if op == OP_MESSAGE:
                        cid, _, log_time, _ = _MSG_HEAD.unpack_from(view, b)
                        if cid in channel_ids:
                            yield cid, log_time, view[b + _MSG_HEAD.size : e]
            else:
                b, e = unit
                cid, _, log_time, _ = _MSG_HEAD.unpack_from(mm, b)
                if cid in channel_ids:
                    yield cid, log_time, bytes(mm[b + _MSG_HEAD.size : e])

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
