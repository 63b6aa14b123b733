"""The array decoder of Odometry payloads against rosbags' deserialiser, field by field."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.sim2real.logio import _odometry_row
from psto_mj.sim2real.odometry_cdr import decode_odometry, frame_ids
from psto_mj.sim2real.schema import ODOM_TYPE, header_msg, make_typestore


def odometry_cdr(rng: np.random.Generator, frame: str, child: str, stamp_ns: int) -> bytes:
    store = make_typestore()
    T = store.types
    vec = T["geometry_msgs/msg/Vector3"]
    p, q, v, w = rng.normal(size=3), rng.normal(size=4), rng.normal(size=3), rng.normal(size=3)
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](*p.tolist()),
        orientation=T["geometry_msgs/msg/Quaternion"](*q.tolist()),
    )
    msg = T[ODOM_TYPE](
        header=header_msg(stamp_ns, frame, store),
        child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=rng.normal(size=36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=vec(*v.tolist()), angular=vec(*w.tolist())),
            covariance=rng.normal(size=36),
        ),
    )
    return bytes(store.serialize_cdr(msg, ODOM_TYPE))


def reference(raw: bytes) -> tuple[tuple[float, ...], int, tuple[str, str]]:
    return _odometry_row(make_typestore().deserialize_cdr(raw, ODOM_TYPE), False)


# frame id lengths 0..7 exercise every alignment of the strings and of the 8-byte pose block
FRAMES = [
    ("", ""),
    ("w", "b"),
    ("odom", "base_link"),
    ("world", "quad0"),
    ("map12", "x"),
    ("camera_init", "body"),
]


def test_every_layout_decodes_to_the_deserialised_fields():
    rng = np.random.default_rng(0)
    raws = [
        odometry_cdr(rng, f, c, 1_700_000_000_000_000_000 + 7 * k + 999_999_990)
        for k, (f, c) in enumerate(FRAMES * 3)
    ]
    ok, rows, stamps, named = decode_odometry(raws)
    assert ok.all()
    for k, raw in enumerate(raws):
        row, stamp, ids = reference(raw)
        np.testing.assert_array_equal(rows[k], row)  # the same doubles, not approximately
        assert stamps[k] == stamp
        assert frame_ids(raw) == ids
    assert named == (1, ("w", "b"))  # the first message with a frame_id ("" has none)


@pytest.mark.parametrize(
    "damage",
    ["truncated", "padded", "big-endian", "string overrun", "too short"],
)
def test_a_payload_off_the_layout_is_left_to_the_deserialiser(damage):
    rng = np.random.default_rng(1)
    good = odometry_cdr(rng, "world", "quad0", 5_000_000_000)
    bad = {
        "truncated": good[:-8],
        "padded": good + b"\0" * 8,
        "big-endian": b"\x00\x00" + good[2:],
        "string overrun": good[:12] + (10_000).to_bytes(4, "little") + good[16:],
        "too short": good[:10],
    }[damage]
    ok, rows, stamps, named = decode_odometry([good, bad, good])
    assert ok.tolist() == [True, False, True]
    assert np.isnan(rows[1]).all() and stamps[1] == 0 and named == (0, ("world", "quad0"))
    np.testing.assert_array_equal(rows[0], rows[2])
