"""Flight-log schema: Swarm-LIO2 topic names, message types and the shared rosbags typestore.

Topics for drone id ``i`` (pursuers and evader alike; docs/log_schema.md):

* ``/quad{i}/lidar_slam/odom`` -- ``nav_msgs/msg/Odometry``. ``pose.pose`` is the world-frame pose.
  ``twist.twist.linear`` is the **world-frame** velocity: this is the Swarm-LIO2 convention the
  project assumes, and it differs from the REP-105 convention (twist in ``child_frame_id``).
  ``twist.twist.angular`` is stored as recorded; the project's writer puts body rates there.
* ``/quad{i}/cloud_registered_body`` -- ``sensor_msgs/msg/PointCloud2``, body frame, float32 ``x y z``.
* ``/livox/lidar`` (optional) -- ``livox_ros_driver2/msg/CustomMsg``, raw Livox scan, LiDAR frame.

Reading and writing both go through :func:`make_typestore`, so there is exactly one definition of
every message type and one CDR serialisation path.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

ODOM_TYPE = "nav_msgs/msg/Odometry"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
LIVOX_TYPE = "livox_ros_driver2/msg/CustomMsg"
LIVOX_POINT_TYPE = "livox_ros_driver2/msg/CustomPoint"
LIVOX_TOPIC = "/livox/lidar"

# Definitions as shipped by livox_ros_driver2 (msg/CustomMsg.msg, msg/CustomPoint.msg).
LIVOX_POINT_MSG = """\
uint32 offset_time
float32 x
float32 y
float32 z
uint8 reflectivity
uint8 tag
uint8 line
"""
LIVOX_MSG = """\
std_msgs/Header header
uint64 timebase
uint32 point_num
uint8 lidar_id
uint8[3] rsvd
CustomPoint[] points
"""

_DRONE_TOPIC = re.compile(r"^/quad(\d+)/")


def odom_topic(drone_id: int) -> str:
    """Odometry topic of drone ``drone_id``."""
    return f"/quad{int(drone_id)}/lidar_slam/odom"


def cloud_topic(drone_id: int) -> str:
    """Registered body-frame point-cloud topic of drone ``drone_id``."""
    return f"/quad{int(drone_id)}/cloud_registered_body"


def drone_id_of(topic: str) -> int | None:
    """Drone id encoded in a ``/quad{i}/...`` topic name, or None for other topics."""
    m = _DRONE_TOPIC.match(topic)
    return int(m.group(1)) if m else None


def livox_types() -> dict:
    """Parsed rosbags field definitions of the Livox driver messages."""
    types = dict(get_types_from_msg(LIVOX_POINT_MSG, LIVOX_POINT_TYPE))
    types.update(get_types_from_msg(LIVOX_MSG, LIVOX_TYPE))
    return types


@lru_cache(maxsize=1)
def make_typestore() -> Typestore:
    """ROS 2 Humble typestore plus the Livox driver types; cached and shared, so never register on it."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(livox_types())
    return store


def ros2msg_definition(msgtype: str, store: Typestore | None = None) -> str:
    """Full ``ros2msg`` schema text (main definition + ``MSG:`` sub-definitions), as rosbag2 writes it."""
    text, _ = (store or make_typestore()).generate_msgdef(msgtype, ros_version=2)
    return text


# --- errors and warnings shared by the decoder, the reader and the writer -------------------------


class LogFormatError(ValueError):
    """A flight log, or a message in it, is not in the expected format; the text says where and why."""


class LogWarning(UserWarning):
    """Something in a flight log was repaired or dropped while reading it."""


class LogTruncatedWarning(LogWarning):
    """The log ends early (no MCAP footer); the complete chunks before the cut were recovered."""


class LogCorruptionWarning(LogWarning):
    """Part of the log failed a CRC or did not parse and was skipped."""


class LogStampWarning(LogWarning):
    """Messages were out of header-stamp order or repeated a stamp; they were sorted / dropped."""


# --- time: one conversion path between float seconds, integer nanoseconds and ROS Time ------------


def seconds_to_ns(t: float) -> int:
    """Float seconds -> the integer nanosecond nearest to that float.

    ``t * 1e9`` would be off by up to 128 ns at epoch times (float64 spacing near 1.7e18 is 256), so the
    whole seconds and the (exactly representable) fraction are converted separately.
    """
    t = float(t)
    whole = math.floor(t)
    return int(whole) * 1_000_000_000 + int(round((t - whole) * 1e9))


def stamp_to_ns(stamp: object) -> int:
    """``builtin_interfaces/Time`` (ROS 2, or ROS 1 ``time`` as rosbags presents it) -> nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


def header_msg(stamp_ns: int, frame_id: str, store: Typestore | None = None) -> object:
    """A ``std_msgs/msg/Header`` with the given stamp; floor division keeps nanosec in [0, 1e9)."""
    store = store or make_typestore()
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"stamp {stamp_ns} ns does not fit a ROS Time (int32 seconds)")
    time = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    return store.types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)
