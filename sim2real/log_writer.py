"""Flight-log writing for the sim-to-real replay (docs/log_schema.md): :class:`LogWriter`.

:class:`LogWriter` writes a rosbag2 folder (``metadata.yaml`` + one MCAP file), or a bare ``.mcap``, the
way a real recorder does: chunked, zstd/lz4-compressed, chunk CRCs, ``ros2msg`` schemas, CDR payloads;
or, with ``storage="sqlite3"``, a rosbag2 sqlite3 folder (through rosbags' writer). Topics default to
the default profile's names for a drone id; ``topic=`` writes any other profile's. It is what the
recorder and the test scenes use; :func:`~psto_mj.sim2real.logio.open_log` reads the result back.
Import it from :mod:`psto_mj.sim2real.logio`, which re-exports it.
"""

from __future__ import annotations

from dataclasses import dataclass
from io import StringIO
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from ruamel.yaml import YAML

from .pointcloud import encode_livox_custom, encode_pointcloud2
from .schema import (
    CLOUD_TYPE,
    LIVOX_TOPIC,
    LIVOX_TYPE,
    ODOM_TYPE,
    POSE_TYPE,
    TF_STATIC_TOPIC,
    TF_TYPE,
    cloud_topic,
    header_msg,
    make_typestore,
    odom_topic,
    ros2msg_definition,
    seconds_to_ns,
)

__all__ = ["LogWriter"]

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
    (receive time) defaults to the header stamp ``t``. ``storage="sqlite3"`` writes a rosbag2 sqlite3
    folder instead (chunking and compression do not apply).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        overwrite: bool = False,
        storage: str = "mcap",
    ) -> None:
        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        bare = self.path.suffix == ".mcap"
        if not overwrite and self.path.exists() and (bare or any(self.path.iterdir())):
            raise FileExistsError(f"{self.path} exists; pass overwrite=True to replace it")
        self._store = make_typestore()
        self._sqlite = None
        if storage == "sqlite3":
            import shutil

            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Rosbag2Writer

            if bare:
                raise ValueError(f"{self.path}: sqlite3 storage writes a rosbag2 folder, not a .mcap file")
            shutil.rmtree(self.path, ignore_errors=True)  # rosbags refuses an existing folder
            self._sqlite = Rosbag2Writer(self.path, version=8, storage_plugin=StoragePlugin.SQLITE3)
            self._sqlite.open()
            self._sqlite_conns: dict[str, object] = {}
        else:
            if not bare:
                self.path.mkdir(parents=True, exist_ok=True)
                (self.path / "metadata.yaml").unlink(missing_ok=True)
            self.mcap_path = self.path if bare else self.path / f"{self.path.name}_0.mcap"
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
        if self._sqlite is not None:
            self._write_sqlite(topic, msgtype, msg, log_time_ns)
            return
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

    def _write_sqlite(self, topic: str, msgtype: str, msg: object, log_time_ns: int) -> None:
        conn = self._sqlite_conns.get(topic)
        if conn is None:
            conn = self._sqlite_conns[topic] = self._sqlite.add_connection(  # type: ignore[union-attr]
                topic, msgtype, typestore=self._store
            )
        elif conn.msgtype != msgtype:  # type: ignore[attr-defined]
            raise ValueError(f"topic {topic} already carries {conn.msgtype}, not {msgtype}")  # type: ignore[attr-defined]
        data = self._store.serialize_cdr(msg, msgtype)
        self._sqlite.write(conn, log_time_ns, data)  # type: ignore[union-attr]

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
        topic: str | None = None,
    ) -> None:
        """One sample (t scalar, vectors (3,) / (4,)) or a batch (t (T,), arrays (T, 3) / (T, 4)).

        ``vel_world`` goes into ``twist.linear`` as given: pass a body-frame velocity for a REP-105 log.
        """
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
            self.write_message(topic or odom_topic(drone_id), S, msg, seconds_to_ns(lts[i]))

    def write_cloud(
        self,
        drone_id: int,
        t: float,
        points_body: np.ndarray,
        log_time: float | None = None,
        extra_fields: dict[str, np.ndarray] | None = None,
        *,
        frame_id: str | None = None,
        topic: str | None = None,
    ) -> None:
        """One body-frame cloud, (N, 3) -> PointCloud2 (float32 x y z + optional extra fields)."""
        fid = frame_id if frame_id is not None else f"quad{drone_id}"
        msg = encode_pointcloud2(points_body, seconds_to_ns(t), fid, extra_fields, store=self._store)
        self.write_message(
            topic or cloud_topic(drone_id),
            CLOUD_TYPE,
            msg,
            seconds_to_ns(t if log_time is None else log_time),
        )

    def write_pose(
        self,
        topic: str,
        t: float,
        pos: np.ndarray,
        quat_wxyz: np.ndarray,
        log_time: float | None = None,
        *,
        frame_id: str = "world",
    ) -> None:
        """One ``geometry_msgs/PoseStamped`` (a motion-capture pose)."""
        T = self._store.types
        q = np.asarray(quat_wxyz, np.float64)
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](*np.asarray(pos, np.float64).tolist()),
            orientation=T["geometry_msgs/msg/Quaternion"](*q[[1, 2, 3, 0]].tolist()),
        )
        msg = T[POSE_TYPE](header=header_msg(seconds_to_ns(t), frame_id, self._store), pose=pose)
        self.write_message(topic, POSE_TYPE, msg, seconds_to_ns(t if log_time is None else log_time))

    def write_tf_static(
        self,
        t: float,
        transforms: list[tuple[str, str, np.ndarray, np.ndarray]],
        topic: str = TF_STATIC_TOPIC,
    ) -> None:
        """One ``tf2_msgs/TFMessage`` of (parent frame, child frame, translation (3,), rotation wxyz (4,))."""
        T = self._store.types
        out = []
        for parent, child, trans, rot in transforms:
            q = np.asarray(rot, np.float64)
            out.append(
                T["geometry_msgs/msg/TransformStamped"](
                    header=header_msg(seconds_to_ns(t), parent, self._store),
                    child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=T["geometry_msgs/msg/Vector3"](*np.asarray(trans, np.float64).tolist()),
                        rotation=T["geometry_msgs/msg/Quaternion"](*q[[1, 2, 3, 0]].tolist()),
                    ),
                )
            )
        self.write_message(topic, TF_TYPE, T[TF_TYPE](transforms=out), seconds_to_ns(t))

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
        if self._sqlite is not None:
            self._sqlite.close()
            return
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
