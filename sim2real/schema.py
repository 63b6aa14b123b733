"""Flight-log schema: message types, the default topic names, errors, and the shared rosbags typestore.

The default (``swarm-lio2-sim``) topics for drone id ``i`` (pursuers and evader alike; other layouts
are topic profiles, :mod:`psto_mj.sim2real.profiles`; docs/log_schema.md):

* ``/quad{i}/lidar_slam/odom`` -- ``nav_msgs/msg/Odometry``. ``pose.pose`` is the world-frame pose.
  ``twist.twist.linear`` is the **world-frame** velocity: this is the Swarm-LIO2 convention the
  project assumes, and it differs from the REP-105 convention (twist in ``child_frame_id``).
  ``twist.twist.angular`` is stored as recorded; the project's writer puts body rates there.
* ``/quad{i}/cloud_registered_body`` -- ``sensor_msgs/msg/PointCloud2``, body frame, float32 ``x y z``.
* ``/livox/lidar`` (optional) -- ``livox_ros_driver2/msg/CustomMsg``, raw Livox scan, LiDAR frame.

Reading and writing both go through :func:`make_typestore`, so there is exactly one definition of
every message type and one CDR serialisation path; :func:`register_types` adds definitions of message
types a log uses but does not carry.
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
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TF_TYPE = "tf2_msgs/msg/TFMessage"
LIVOX_TOPIC = "/livox/lidar"
TF_STATIC_TOPIC = "/tf_static"
SIM_ODOM_TOPIC = "/quad{i}/lidar_slam/odom"
SIM_CLOUD_TOPIC = "/quad{i}/cloud_registered_body"
"""The simulated Swarm-LIO2 names (``{i}`` the drone id): the default profile and the recorder's."""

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


def topic_of(pattern: str, drone_id: int) -> str:
    """A topic name from a profile pattern: ``{i}`` replaced by the drone id (bare names unchanged)."""
    return pattern.replace("{i}", str(int(drone_id)))


def topic_regex(pattern: str) -> re.Pattern[str]:
    """A regex matching the names ``pattern`` makes, the drone id as group 1 (when it has ``{i}``)."""
    return re.compile("^" + re.escape(pattern).replace(re.escape("{i}"), r"(\d+)") + "$")


def odom_topic(drone_id: int) -> str:
    """Odometry topic of drone ``drone_id`` in the default profile."""
    return topic_of(SIM_ODOM_TOPIC, drone_id)


def cloud_topic(drone_id: int) -> str:
    """Registered body-frame point-cloud topic of drone ``drone_id`` in the default profile."""
    return topic_of(SIM_CLOUD_TOPIC, drone_id)


def drone_id_of(topic: str) -> int | None:
    """Drone id encoded in a ``/quad{i}/...`` topic name, or None for other topics."""
    m = _DRONE_TOPIC.match(topic)
    return int(m.group(1)) if m else None


def livox_types() -> dict:
    """Parsed rosbags field definitions of the Livox driver messages."""
    types = dict(get_types_from_msg(LIVOX_POINT_MSG, LIVOX_POINT_TYPE))
    types.update(get_types_from_msg(LIVOX_MSG, LIVOX_TYPE))
    return types


_EXTRA_TYPES: dict[str, str] = {}  # msgtype -> .msg text, from register_types


@lru_cache(maxsize=1)
def make_typestore() -> Typestore:
    """ROS 2 Humble typestore plus the Livox driver types and :func:`register_types`' additions; cached
    and shared, so never register on it directly."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(livox_types())
    for name, text in _EXTRA_TYPES.items():
        store.register(get_types_from_msg(text, name))
    return store


def register_types(definitions: dict[str, str]) -> None:
    """Add message definitions (``{"pkg/msg/Type": ".msg text"}``) for types a log uses but does not carry
    (sqlite3 bags of older ROS 2 releases store none). Logs opened afterwards decode them."""
    for name, text in definitions.items():
        try:
            get_types_from_msg(text, name)
        except Exception as err:  # noqa: BLE001 -- rosbags raises several types for a bad .msg
            raise ValueError(f"the definition of {name} does not parse: {err}") from err
    _EXTRA_TYPES.update(definitions)
    make_typestore.cache_clear()


def known_type(msgtype: str, store: Typestore) -> bool:
    """Whether ``store`` can deserialise ``msgtype`` (``pkg/Type`` and ``pkg/msg/Type`` alike)."""
    parts = msgtype.split("/")
    name = f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else msgtype
    return name in store.types or msgtype in store.types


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


class LogValueWarning(LogWarning):
    """Messages with non-finite values or unusable quaternions were dropped; near-unit ones normalised."""


class LogClockWarning(LogWarning):
    """The log's clocks jump or disagree; the text says what was done (segments, re-timed deliveries)."""


class UnknownMessageTypeError(LogFormatError):
    """A topic's message type is neither defined in the log nor known to the type store (not corruption)."""


class ClockDisagreementError(LogFormatError):
    """Logs of one flight (or a log's two clocks) disagree by more than can be a recording delay."""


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
