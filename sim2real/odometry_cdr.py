"""``nav_msgs/Odometry`` CDR payloads decoded as arrays, a batch of same-layout messages at a time.

A log carries odometry at 100-200 Hz per drone, and rosbags' generic deserialiser costs about
0.1 ms a message: a few minutes of flight spend seconds just reading poses. Every message of one
topic normally has the same byte layout (the same frame id strings), so the fields sit at the same
offsets: :func:`decode_odometry` views each such group as one (messages, bytes) array and reads the
13 values and the stamp as columns. Messages that do not fit a group's layout exactly (another
endianness, a truncated or padded payload) are left for the caller's generic path, so a damaged
message is judged by the same deserialiser as before.

CDR layout (little-endian, offsets after the 4-byte encapsulation header, each field aligned to its
size): stamp sec int32 @0, nanosec uint32 @4, frame_id (uint32 length incl. NUL, bytes) @8,
child_frame_id (aligned 4), then 8-aligned pose position (3 f64), orientation (x y z w), covariance
(36), twist linear (3), angular (3), covariance (36).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

_CDR_LE = b"\x00\x01"
_POSE_TO_END = 7 * 8 + 36 * 8 + 6 * 8 + 36 * 8  # pose, its covariance, twist, its covariance


def _layout(raw: bytes | memoryview) -> tuple[int, int, int] | None:
    """(frame_id length, child_frame_id length, offset of the pose) when ``raw`` is exactly a
    little-endian Odometry of that layout, else None."""
    size = len(raw)
    if size < 16 or bytes(raw[:2]) != _CDR_LE:
        return None
    n1 = int.from_bytes(raw[12:16], "little")
    child = 4 + ((12 + n1 + 3) & ~3)  # absolute offset of the child_frame_id's length
    if child + 4 > size:
        return None
    n2 = int.from_bytes(raw[child : child + 4], "little")
    pose = 4 + ((child - 4 + 4 + n2 + 7) & ~7)
    if pose + _POSE_TO_END != size:
        return None
    return n1, n2, pose


def frame_ids(raw: bytes | memoryview) -> tuple[str, str] | None:
    """(frame_id, child_frame_id) of a payload :func:`decode_odometry` decodes, else None."""
    lay = _layout(raw)
    return None if lay is None else _frame_ids(raw, lay[0], lay[1])


def _frame_ids(raw: bytes | memoryview, n1: int, n2: int) -> tuple[str, str]:
    child = 4 + ((12 + n1 + 3) & ~3)
    frame = bytes(raw[16 : 16 + n1]).rstrip(b"\0").decode("utf-8", "replace")
    child_id = bytes(raw[child + 4 : child + 4 + n2]).rstrip(b"\0").decode("utf-8", "replace")
    return frame, child_id


def decode_odometry(
    raws: Sequence[bytes | memoryview],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, tuple[str, str]] | None]:
    """Decode the Odometry payloads ``raws`` that fit a fixed layout.

    Returns ``(ok, rows, stamps, frames)``: ``ok`` (M,) bool marks the payloads decoded here (the
    others need the generic deserialiser); ``rows`` (M, 13) position, quaternion (w x y z), linear
    and angular twist; ``stamps`` (M,) header stamps in ns; ``frames`` the (frame_id,
    child_frame_id) of the first decoded payload whose frame_id is not empty, with its index (None
    if there is none). Rows of payloads not decoded are NaN, their stamps 0.
    """
    m = len(raws)
    ok = np.zeros(m, bool)
    rows = np.full((m, 13), np.nan)
    stamps = np.zeros(m, np.int64)
    groups: dict[tuple[int, int, int], list[int]] = defaultdict(list)
    for k, raw in enumerate(raws):
        if (lay := _layout(raw)) is not None:
            groups[lay].append(k)
    first_named: tuple[int, tuple[str, str]] | None = None
    for (n1, n2, pose), idx in groups.items():
        size = pose + _POSE_TO_END
        buf = np.frombuffer(b"".join(raws[k] for k in idx), np.uint8).reshape(len(idx), size)
        sec = buf[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = buf[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        f64 = buf[:, pose:].copy().view("<f8")  # (n, 85): pos 3, quat 4, cov 36, lin 3, ang 3, cov 36
        take = np.array(idx)
        rows[take, 0:3] = f64[:, 0:3]
        rows[take, 3] = f64[:, 6]
        rows[take, 4:7] = f64[:, 3:6]
        rows[take, 7:13] = f64[:, 43:49]
        stamps[take] = sec * 1_000_000_000 + nsec
        ok[take] = True
        if n1 > 1 and (first_named is None or idx[0] < first_named[0]):
            first_named = (idx[0], _frame_ids(raws[idx[0]], n1, n2))
    return ok, rows, stamps, first_named
