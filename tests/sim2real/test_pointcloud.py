"""PointCloud2 / Livox decoding: layouts are read from the message, never assumed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from psto_mj.sim2real.pointcloud import (
    decode_livox_custom,
    decode_pointcloud2,
    encode_livox_custom,
    encode_pointcloud2,
    pointcloud2_fields,
)
from psto_mj.sim2real.schema import CLOUD_TYPE, LIVOX_TYPE, LogFormatError, header_msg, make_typestore

STORE = make_typestore()
F4, F8, I2, U1 = 7, 8, 3, 2  # sensor_msgs/PointField datatype codes


def cloud(fields, rec: np.ndarray, *, height=1, row_pad=0, bigendian=False, point_step=None, data=None):
    """A PointCloud2 from a structured array ``rec`` (height*width points) and an explicit field list."""
    step = point_step or rec.dtype.itemsize
    width = rec.size // height
    rows = rec.reshape(height, width)
    if data is None:
        pad = np.full(row_pad, 0xAB, np.uint8).tobytes()  # junk in row padding must be ignored
        data = b"".join(rows[r].tobytes() + pad for r in range(height))
    pf = STORE.types["sensor_msgs/msg/PointField"]
    return STORE.types[CLOUD_TYPE](
        header=header_msg(12_500_000_000, "body", STORE),
        height=height,
        width=width,
        fields=[pf(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields],
        is_bigendian=bigendian,
        point_step=step,
        row_step=width * step + row_pad,
        data=np.frombuffer(data, np.uint8),
        is_dense=True,
    )


def structured(names, formats, offsets, itemsize, n, seed=0):
    rec = np.zeros(
        n, np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": itemsize})
    )
    rng = np.random.default_rng(seed)
    for name in names:
        rec[name] = rng.normal(size=n) * 10 if rec.dtype[name].kind == "f" else rng.integers(0, 100, n)
    return rec


def expected_xyz(rec):
    return np.stack([rec["x"], rec["y"], rec["z"]], 1).astype(np.float32)


def test_extra_fields_before_xyz_with_padding():
    names = ["intensity", "x", "y", "z", "tag", "line"]
    rec = structured(names, ["<f4"] * 4 + ["u1", "u1"], [0, 4, 8, 12, 16, 17], 24, 50)
    msg = cloud(
        [
            ("intensity", 0, F4, 1),
            ("x", 4, F4, 1),
            ("y", 8, F4, 1),
            ("z", 12, F4, 1),
            ("tag", 16, U1, 1),
            ("line", 17, U1, 1),
        ],
        rec,
    )
    assert np.array_equal(decode_pointcloud2(msg), expected_xyz(rec))
    f = pointcloud2_fields(msg, ["tag", "line", "intensity"])
    assert np.array_equal(f["tag"], rec["tag"]) and np.array_equal(f["intensity"], rec["intensity"])


def test_float64_xyz_in_shuffled_order():
    rec = structured(["z", "x", "y", "t"], ["<f8", "<f8", "<f8", "<f4"], [0, 8, 16, 24], 32, 40)
    msg = cloud([("z", 0, F8, 1), ("x", 8, F8, 1), ("y", 16, F8, 1), ("t", 24, F4, 1)], rec)
    assert np.array_equal(decode_pointcloud2(msg), expected_xyz(rec))


def test_big_endian():
    rec = structured(["x", "y", "z", "intensity"], [">f4"] * 4, [0, 4, 8, 12], 16, 30)
    msg = cloud(
        [("x", 0, F4, 1), ("y", 4, F4, 1), ("z", 8, F4, 1), ("intensity", 12, F4, 1)], rec, bigendian=True
    )
    assert np.array_equal(decode_pointcloud2(msg), expected_xyz(rec))


def test_organised_cloud_with_row_padding():
    rec = structured(["x", "y", "z"], ["<f4"] * 3, [0, 4, 8], 16, 4 * 7)
    msg = cloud([("x", 0, F4, 1), ("y", 4, F4, 1), ("z", 8, F4, 1)], rec, height=4, row_pad=8)
    assert msg.row_step == 7 * 16 + 8
    assert np.array_equal(decode_pointcloud2(msg), expected_xyz(rec))


def test_integer_xyz_and_count_gt_1():
    rec = structured(["x", "y", "z"], ["<i2"] * 3, [0, 2, 4], 12, 10)
    msg = cloud([("x", 0, I2, 1), ("y", 2, I2, 1), ("z", 4, I2, 1), ("rgb", 6, U1, 3)], rec)
    out = decode_pointcloud2(msg)
    assert out.dtype == np.float32 and np.array_equal(out, expected_xyz(rec))


def test_non_finite_points_dropped_even_if_is_dense():
    rec = structured(["x", "y", "z"], ["<f4"] * 3, [0, 4, 8], 12, 10)
    rec["x"][2], rec["z"][5], rec["y"][7] = np.nan, np.inf, -np.inf
    out = decode_pointcloud2(cloud([("x", 0, F4, 1), ("y", 4, F4, 1), ("z", 8, F4, 1)], rec))
    assert np.array_equal(out, np.delete(expected_xyz(rec), [2, 5, 7], axis=0))


def test_empty_cloud():
    rec = structured(["x", "y", "z"], ["<f4"] * 3, [0, 4, 8], 12, 0)
    assert decode_pointcloud2(cloud([("x", 0, F4, 1), ("y", 4, F4, 1), ("z", 8, F4, 1)], rec)).shape == (0, 3)


XYZ_FIELDS = [("x", 0, F4, 1), ("y", 4, F4, 1), ("z", 8, F4, 1)]


@pytest.mark.parametrize(
    ("fields", "kwargs", "match"),
    [
        ([("x", 0, F4, 1), ("y", 4, F4, 1)], {}, r"no field\(s\) \['z'\]"),
        (XYZ_FIELDS + [("intensity", 12, F4, 1)], {}, "beyond point_step=12"),
        ([("x", 0, F4, 1), ("y", 4, F4, 1), ("z", 10, F4, 1)], {}, "field 'z'.*beyond point_step"),
        ([("x", 0, 42, 1), ("y", 4, F4, 1), ("z", 8, F4, 1)], {}, "unknown PointField datatype 42"),
        (XYZ_FIELDS, {"data": b"\0" * 100}, "data has 100 bytes"),
    ],
)
def test_malformed_clouds_raise(fields, kwargs, match):
    rec = structured(["x", "y", "z"], ["<f4"] * 3, [0, 4, 8], 12, 10)
    with pytest.raises(LogFormatError, match=match) as err:
        decode_pointcloud2(cloud(fields, rec, **kwargs), context="/quad3/cloud_registered_body")
    assert "/quad3/cloud_registered_body" in str(err.value) and "12.500000000 s" in str(err.value)


def test_row_step_too_small_raises():
    rec = structured(["x", "y", "z"], ["<f4"] * 3, [0, 4, 8], 12, 10)
    msg = cloud(XYZ_FIELDS, rec)
    msg.row_step = 60
    with pytest.raises(LogFormatError, match="row_step=60"):
        decode_pointcloud2(msg)


def test_encode_cdr_round_trip_with_extra_fields():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(1000, 3)).astype(np.float32)
    extra = {
        "intensity": rng.random(1000).astype(np.float32),
        "tag": rng.integers(0, 255, 1000).astype(np.uint8),
        "line": rng.integers(0, 4, 1000).astype(np.uint8),
        "t": rng.random(1000),
    }
    msg = encode_pointcloud2(pts, 7_000_000_123, "quad0", extra)
    back = STORE.deserialize_cdr(STORE.serialize_cdr(msg, CLOUD_TYPE), CLOUD_TYPE)
    assert np.array_equal(decode_pointcloud2(back), pts)
    f = pointcloud2_fields(back, list(extra))
    for name, values in extra.items():
        assert np.array_equal(f[name], values), name
    assert back.point_step % 8 == 0 and back.header.stamp.nanosec == 123


def test_decode_speed_20k_points():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(20_000, 3)).astype(np.float32)
    raw = STORE.serialize_cdr(encode_pointcloud2(pts, 0, "b", {"intensity": pts[:, 0].copy()}), CLOUD_TYPE)
    t0 = time.perf_counter()
    for _ in range(50):
        out = decode_pointcloud2(STORE.deserialize_cdr(raw, CLOUD_TYPE))
    per_cloud = (time.perf_counter() - t0) / 50
    assert np.array_equal(out, pts)
    assert per_cloud < 5e-3, f"{per_cloud * 1e3:.2f} ms per 20k-point cloud"


def test_livox_round_trip():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(300, 3)).astype(np.float32)
    pts[10] = np.nan
    msg = encode_livox_custom(pts, 5_000_000_000, reflectivity=np.arange(300) % 256, line=np.arange(300) % 4)
    back = STORE.deserialize_cdr(STORE.serialize_cdr(msg, LIVOX_TYPE), LIVOX_TYPE)
    assert back.point_num == 300 and back.points[7].line == 3 and back.points[7].reflectivity == 7
    assert np.array_equal(decode_livox_custom(back), np.delete(pts, 10, axis=0))
