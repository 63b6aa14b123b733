"""PointCloud2 and Livox CustomMsg <-> numpy.

Decoding never assumes a layout: it reads ``fields`` (name, offset, datatype, count), ``point_step``,
``row_step``, ``height``/``width`` and ``is_bigendian`` from the message and builds a strided numpy
view over ``data`` (no per-point Python), so extra fields in any order and padding are harmless.
Decoded clouds keep only LiDAR returns (:func:`returns_only`): points with a NaN/inf coordinate are
dropped whatever ``is_dense`` claims (drivers get it wrong), so are exact ``(0, 0, 0)`` points (how
Ouster and other drivers mark "no return", 65 % of a real indoor scan) and points farther than
:data:`MAX_COORD` from the sensor (float32 garbage such as 3e38 would overflow the encoder's range).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numba import njit

from .schema import (
    CLOUD_TYPE,
    LIVOX_POINT_TYPE,
    LIVOX_TYPE,
    LogFormatError,
    Typestore,
    header_msg,
    make_typestore,
    stamp_to_ns,
)

# sensor_msgs/PointField datatype codes -> numpy scalar kinds (byte order added per message).
POINTFIELD_DTYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_CODE_OF_DTYPE = {np.dtype(v).newbyteorder("<"): k for k, v in POINTFIELD_DTYPES.items()}
XYZ = ("x", "y", "z")
MAX_COORD = 1.0e4
"""A point farther than this (m) is no LiDAR return (long-range sensors reach a few hundred metres)."""


def _where(msg: object, context: str) -> str:
    """'<topic> message stamped <t> s' for error texts."""
    try:
        ns = stamp_to_ns(msg.header.stamp)  # type: ignore[attr-defined]
        stamp = f"stamped {ns / 1e9:.9f} s"
    except (AttributeError, TypeError, ValueError):
        stamp = "(no readable stamp)"
    return f"{context or 'PointCloud2'} message {stamp}"


def pointcloud2_fields(
    msg: object, names: Sequence[str] = XYZ, *, context: str = ""
) -> dict[str, np.ndarray]:
    """Named fields of a ``sensor_msgs/PointCloud2`` as (height*width,) arrays in their stored type.

    All points are returned (no NaN filtering); a field with ``count > 1`` yields its first element.
    Raises LogFormatError (naming ``context``, e.g. the topic, and the stamp) for missing fields, fields
    outside ``point_step``, unknown datatypes of requested fields, or ``data`` of the wrong length.
    """
    where = _where(msg, context)
    height, width = int(msg.height), int(msg.width)  # type: ignore[attr-defined]
    point_step, row_step = int(msg.point_step), int(msg.row_step)  # type: ignore[attr-defined]
    order = ">" if msg.is_bigendian else "<"  # type: ignore[attr-defined]

    layout: dict[str, tuple[int, str]] = {}
    for f in msg.fields:  # type: ignore[attr-defined]
        kind = POINTFIELD_DTYPES.get(int(f.datatype))
        if kind is None:
            if f.name in names:
                raise LogFormatError(
                    f"{where}: field {f.name!r} has unknown PointField datatype {f.datatype}"
                )
            continue  # an exotic extra field we do not read cannot hurt
        size = np.dtype(kind).itemsize * max(int(f.count), 1)
        if int(f.offset) + size > point_step:
            raise LogFormatError(
                f"{where}: field {f.name!r} (offset {f.offset}, {size} bytes) extends beyond "
                f"point_step={point_step}; the cloud's layout is inconsistent"
            )
        layout.setdefault(f.name, (int(f.offset), order + kind))  # first wins on duplicate names

    if missing := [n for n in names if n not in layout]:
        raise LogFormatError(f"{where}: no field(s) {missing} (fields present: {sorted(layout) or 'none'})")

    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)  # type: ignore[attr-defined]
    if height * width == 0:
        if data.size:
            raise LogFormatError(
                f"{where}: height={height}, width={width} (no points) but data has {data.size} bytes; "
                f"the message is damaged"
            )
        return {n: np.empty(0, np.dtype(layout[n][1])) for n in names}
    if row_step < width * point_step:
        raise LogFormatError(
            f"{where}: row_step={row_step} is smaller than width*point_step={width}*{point_step}"
        )
    if data.size != height * row_step:
        raise LogFormatError(
            f"{where}: data has {data.size} bytes, but height*row_step={height}*{row_step}="
            f"{height * row_step} (width={width}, point_step={point_step}); the message is damaged"
        )
    dtype = np.dtype(
        {
            "names": list(names),
            "formats": [layout[n][1] for n in names],
            "offsets": [layout[n][0] for n in names],
            "itemsize": point_step,
        }
    )
    # A strided view: rows may carry padding beyond width*point_step, points beyond their fields.
    view = np.ndarray(shape=(height, width), dtype=dtype, buffer=data, strides=(row_step, point_step))
    return {n: view[n].reshape(-1) for n in names}


def returns_only(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Stack to (N, 3) float32 and keep the returns: finite, not (0, 0, 0), within MAX_COORD of the sensor."""
    if all(a.dtype in _JIT_DTYPES for a in (x, y, z)):
        pts = np.empty((x.shape[0], 3), np.float32)
        n = _gather_returns(x, y, z, np.float32(MAX_COORD) ** 2, pts)
        return pts if n == pts.shape[0] else pts[:n].copy()  # a copy frees the dropped rows' memory
    return _returns_numpy(x, y, z)


# Native-order float fields (every real driver): one fused pass, 10x the numpy passes on a 130k scan.
_JIT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


@njit(cache=True, error_model="numpy")
def _gather_returns(x, y, z, bound_sq, out):  # numba kernel: typed by its first call
    """Write the returns into ``out`` in order; their count. The same float32 test as the numpy path."""
    n = 0
    for i in range(x.shape[0]):
        px, py, pz = np.float32(x[i]), np.float32(y[i]), np.float32(z[i])
        sq = px * px
        sq += py * py
        sq += pz * pz
        if sq > 0 and sq <= bound_sq:  # NaN fails both; inf (and overflow to inf) exceeds the bound
            out[n, 0], out[n, 1], out[n, 2] = px, py, pz
            n += 1
    return n


def _returns_numpy(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """:func:`returns_only` for fields numba cannot read (integers, byte-swapped floats)."""
    pts = np.empty((x.shape[0], 3), np.float32)
    pts[:, 0], pts[:, 1], pts[:, 2] = x, y, z
    # One squared norm decides all three: NaN fails both comparisons, inf and 3e38 (overflowing to inf)
    # exceed the bound, and (0, 0, 0) -- like anything within 1e-19 m, no return either -- is not > 0.
    # Seven passes over (N,) instead of a dozen over (N, 3): 7x faster on a 130k-point scan.
    with np.errstate(over="ignore", invalid="ignore"):
        sq = pts[:, 0] * pts[:, 0]
        sq += pts[:, 1] * pts[:, 1]
        sq += pts[:, 2] * pts[:, 2]
    keep = (sq > 0) & (sq <= np.float32(MAX_COORD) ** 2)
    return pts if keep.all() else pts[keep]


def decode_pointcloud2(msg: object, *, context: str = "") -> np.ndarray:
    """``sensor_msgs/PointCloud2`` -> (N, 3) float32 x y z of the returns (:func:`returns_only`)."""
    f = pointcloud2_fields(msg, XYZ, context=context)
    return returns_only(f["x"], f["y"], f["z"])


def encode_pointcloud2(
    points: np.ndarray,
    stamp_ns: int,
    frame_id: str,
    extra_fields: Mapping[str, np.ndarray] | None = None,
    *,
    store: Typestore | None = None,
) -> object:
    """(N, 3) points -> a ``sensor_msgs/PointCloud2`` (float32 x y z at offsets 0, 4, 8, little endian).

    ``extra_fields`` maps a field name (e.g. ``intensity``, ``tag``, ``line``) to an (N,) array whose
    dtype is one of the PointField types; each is aligned to its own size after x y z.
    """
    store = store or make_typestore()
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    n = pts.shape[0]
    names, formats, offsets = list(XYZ), ["<f4"] * 3, [0, 4, 8]
    columns = [pts[:, 0], pts[:, 1], pts[:, 2]]
    end = 12
    for name, values in (extra_fields or {}).items():
        arr = np.asarray(values).reshape(-1)
        dt = arr.dtype.newbyteorder("<")
        if dt not in _CODE_OF_DTYPE or arr.shape[0] != n:
            raise ValueError(
                f"extra field {name!r}: need ({n},) of a PointField dtype, got {arr.shape} {arr.dtype}"
            )
        end = -(-end // dt.itemsize) * dt.itemsize
        names.append(name)
        formats.append(dt.str)
        offsets.append(end)
        columns.append(arr)
        end += dt.itemsize
    align = max(np.dtype(f).itemsize for f in formats)
    point_step = -(-end // align) * align
    rec = np.zeros(
        n, np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    )
    for name, col in zip(names, columns, strict=True):
        rec[name] = col
    field_cls = store.types["sensor_msgs/msg/PointField"]
    fields = [
        field_cls(name=nm, offset=off, datatype=_CODE_OF_DTYPE[np.dtype(fmt)], count=1)
        for nm, fmt, off in zip(names, formats, offsets, strict=True)
    ]
    return store.types[CLOUD_TYPE](
        header=header_msg(stamp_ns, frame_id, store),
        height=1,
        width=n,
        fields=fields,
        is_bigendian=False,
        point_step=point_step,
        row_step=point_step * n,
        data=np.frombuffer(rec.tobytes(), np.uint8),
        is_dense=bool(np.isfinite(pts).all()),
    )


def decode_livox_custom(msg: object, *, context: str = "") -> np.ndarray:
    """``livox_ros_driver2/CustomMsg`` -> (N, 3) float32 x y z (LiDAR frame) of the returns."""
    pts = msg.points  # type: ignore[attr-defined]
    try:
        x = np.fromiter((p.x for p in pts), np.float32, len(pts))
        y = np.fromiter((p.y for p in pts), np.float32, len(pts))
        z = np.fromiter((p.z for p in pts), np.float32, len(pts))
    except (AttributeError, TypeError) as err:
        raise LogFormatError(
            f"{_where(msg, context or 'CustomMsg')}: points are not Livox CustomPoints ({err})"
        ) from None
    return returns_only(x, y, z)


def encode_livox_custom(
    points: np.ndarray,
    stamp_ns: int,
    frame_id: str = "livox_frame",
    *,
    offset_time: np.ndarray | None = None,
    reflectivity: np.ndarray | None = None,
    tag: np.ndarray | None = None,
    line: np.ndarray | None = None,
    lidar_id: int = 0,
    store: Typestore | None = None,
) -> object:
    """(N, 3) points -> a ``livox_ros_driver2/CustomMsg``; ``timebase`` is the header stamp in ns."""
    store = store or make_typestore()
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    n = pts.shape[0]

    def col(values: np.ndarray | None, dtype: type) -> list[int]:
        return (
            np.zeros(n, dtype).tolist() if values is None else np.asarray(values, dtype).reshape(n).tolist()
        )

    point_cls = store.types[LIVOX_POINT_TYPE]
    xs, ys, zs = pts.T.tolist() if n else ([], [], [])
    cols = zip(
        col(offset_time, np.uint32),
        xs,
        ys,
        zs,
        col(reflectivity, np.uint8),
        col(tag, np.uint8),
        col(line, np.uint8),
        strict=True,
    )
    cloud = [
        point_cls(offset_time=ot, x=x, y=y, z=z, reflectivity=r, tag=tg, line=ln)
        for ot, x, y, z, r, tg, ln in cols
    ]
    return store.types[LIVOX_TYPE](
        header=header_msg(stamp_ns, frame_id, store),
        timebase=int(stamp_ns),
        point_num=n,
        lidar_id=int(lidar_id),
        rsvd=np.zeros(3, np.uint8),
        points=cloud,
    )
