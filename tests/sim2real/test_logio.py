"""Flight-log I/O: round trip, interoperability, ROS 1, damaged MCAP recovery, stamp repair, CLI."""

from __future__ import annotations

import contextlib
import io
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer

from psto_mj.sim2real.logio import (
    LogCorruptionWarning,
    LogFormatError,
    LogStampWarning,
    LogTruncatedWarning,
    LogWriter,
    main,
    open_log,
)
from psto_mj.sim2real.pointcloud import encode_pointcloud2
from psto_mj.sim2real.schema import (
    CLOUD_TYPE,
    ODOM_TYPE,
    cloud_topic,
    header_msg,
    make_typestore,
    odom_topic,
    seconds_to_ns,
)

DRONES = (0, 1, 2)
N_ODOM, N_CLOUD, N_POINTS = 200, 20, 400  # 100 Hz odometry and 10 Hz clouds for 2 s


def make_truth(seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    truth: dict = {}
    for d in DRONES:
        q = rng.normal(size=(N_ODOM, 4))
        truth[d] = {
            "t": 1_700_000_000 + d * 1e-3 + np.arange(N_ODOM) * 0.01,
            "pos": rng.normal(size=(N_ODOM, 3)) * 5,
            "quat": q / np.linalg.norm(q, axis=1, keepdims=True),
            "vel": rng.normal(size=(N_ODOM, 3)),
            "ang_vel": rng.normal(size=(N_ODOM, 3)),
            "cloud_t": 1_700_000_000 + np.arange(N_CLOUD) * 0.1,
            "clouds": [rng.normal(size=(N_POINTS, 3)).astype(np.float32) for _ in range(N_CLOUD)],
        }
    return truth


def write_log(path: Path, truth: dict, skip_odom: tuple[int, ...] = (), compression: str = "zstd") -> Path:
    """Interleaved in time like a recorder: odometry of all drones, a cloud every 10th step; 16 kB chunks."""
    with LogWriter(path, chunk_size=16 * 1024, compression=compression) as w:
        for k in range(N_ODOM):
            for d in DRONES:
                s = truth[d]
                if d not in skip_odom:
                    w.write_odometry(d, s["t"][k], s["pos"][k], s["quat"][k], s["vel"][k], s["ang_vel"][k])
                if k % 10 == 0:
                    c = k // 10
                    w.write_cloud(
                        d,
                        s["cloud_t"][c],
                        s["clouds"][c],
                        log_time=s["cloud_t"][c] + 0.03,
                        extra_fields={"intensity": s["clouds"][c][:, 0] * 2},
                    )
    return path


@pytest.fixture(scope="module")
def truth() -> dict:
    return make_truth()


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory, truth) -> Path:
    return write_log(tmp_path_factory.mktemp("logs") / "flight", truth)


def mcap_of(folder: Path) -> Path:
    (f,) = folder.glob("*.mcap")
    return f


def damaged_copy(src: Path, dst: Path, data: bytes) -> Path:
    shutil.copytree(src, dst)
    mcap_of(dst).write_bytes(data)
    return dst


def chunk_spans(data: bytes) -> tuple[list[tuple[int, int, list[int]]], dict[int, str]]:
    """(start, end, channel ids of its messages) per chunk, read independently with the mcap library."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        rec = data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length]
        (chunk,) = records(rec)
        out.append(
            (
                ci.chunk_start_offset,
                ci.chunk_start_offset + ci.chunk_length,
                [r.channel_id for r in breakup_chunk(chunk) if isinstance(r, Message)],
            )
        )
    return out, {cid: ch.topic for cid, ch in summary.channels.items()}


def records(data: bytes, **kw) -> list:
    """Top-level records of an MCAP fragment (the stream reader raises EndOfFile where a fragment ends)."""
    out = []
    with contextlib.suppress(EndOfFile):
        out.extend(StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True, **kw).records)
    return out


def open_quietly(path: Path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = open_log(path, **kw)
    return log, caught


# --- round trip ------------------------------------------------------------------------------------


def test_round_trip_odometry_exact(log_dir, truth):
    log, caught = open_quietly(log_dir)
    assert not caught and log.drone_ids() == [0, 1, 2] and log.format == "MCAP"
    for d in DRONES:
        o, s = log.odometry(d), truth[d]
        assert len(o) == N_ODOM and o.topic == odom_topic(d)
        assert o.stamp_ns.tolist() == [seconds_to_ns(t) for t in s["t"]]  # exact, in integer ns
        assert np.array_equal(o.t, o.stamp_ns / 1e9)
        # float64 seconds resolve 0.24 us at epoch times; the stamps are as exact as that allows
        np.testing.assert_allclose(o.t, s["t"], rtol=0, atol=2.4e-7)
        np.testing.assert_allclose(o.log_time, s["t"], rtol=0, atol=2.4e-7)
        for key in ("pos", "quat", "vel", "ang_vel"):
            assert np.array_equal(getattr(o, key), s[key]), key  # float64 in CDR: bit-exact
        assert o.pos.shape == (N_ODOM, 3) and o.quat.shape == (N_ODOM, 4) and o.t.dtype == np.float64
        assert (o.frame_id, o.child_frame_id) == ("world", f"quad{d}")


def test_round_trip_clouds_exact_and_lazy(log_dir, truth):
    log = open_log(log_dir)
    for d in DRONES:
        stream = log.clouds(d)
        assert len(stream) == N_CLOUD
        np.testing.assert_allclose(stream.t, truth[d]["cloud_t"], rtol=0, atol=2.4e-7)
        np.testing.assert_allclose(stream.log_time - stream.t, 0.03, atol=1e-6)  # receive delay kept
        n = 0
        for (_t, pts), ref in zip(stream, truth[d]["clouds"], strict=True):
            assert pts.dtype == np.float32 and np.array_equal(pts, ref)
            n += 1
        assert n == N_CLOUD
        frame = next(stream.frames())
        assert frame.frame_id == f"quad{d}" and frame.log_time == pytest.approx(frame.t + 0.03)


def test_writer_makes_chunked_compressed_crc_checked_mcap(log_dir):
    data = mcap_of(log_dir).read_bytes()
    chunks = [
        r
        for r in StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records
        if isinstance(r, Chunk)
    ]
    assert len(chunks) > 20
    assert all(c.compression == "zstd" and c.uncompressed_crc != 0 for c in chunks)
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}


def test_rosbags_anyreader_reads_our_log(log_dir, truth):
    with AnyReader([log_dir]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts[odom_topic(1)] == N_ODOM and counts[cloud_topic(2)] == N_CLOUD
        conns = [c for c in reader.connections if c.topic == odom_topic(1)]
        pos = [
            (m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z)
            for m in (reader.deserialize(raw, ODOM_TYPE) for _, _, raw in reader.messages(conns))
        ]
    assert np.array_equal(np.array(pos), truth[1]["pos"])


def test_mcap_ros2_support_decodes_our_log(log_dir, truth):
    with mcap_of(log_dir).open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        msgs = [m for _, _, _, m in reader.iter_decoded_messages(topics=[odom_topic(2)])]
    assert len(msgs) == N_ODOM and msgs[5].twist.twist.linear.y == truth[2]["vel"][5, 1]


def test_bare_mcap_file_and_batch_writes(tmp_path, truth):
    s = truth[0]
    with LogWriter(tmp_path / "bare.mcap", compression="lz4") as w:
        w.write_odometry(0, s["t"], s["pos"], s["quat"], s["vel"])  # a whole (T,) batch at once
        w.write_livox(s["t"][0], s["clouds"][0], reflectivity=np.arange(N_POINTS) % 256)
    assert not (tmp_path / "metadata.yaml").exists()
    log = open_log(tmp_path / "bare.mcap")
    o = log.odometry(0)
    assert np.array_equal(o.pos, s["pos"]) and np.array_equal(o.ang_vel, np.zeros((N_ODOM, 3)))
    ((t, pts),) = log.livox_clouds().load()
    assert t == o.t[0] and np.array_equal(pts, s["clouds"][0])
    assert log.duration == pytest.approx(s["t"][-1] - s["t"][0], abs=1e-6)
    (_, raw_msg), *_ = log.messages("/livox/lidar")
    assert raw_msg.points[3].reflectivity == 3
    with pytest.raises(FileExistsError):
        LogWriter(tmp_path / "bare.mcap")


def test_ros1_bag_is_read(tmp_path, truth):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store, s = get_typestore(Stores.ROS1_NOETIC), truth[0]
    T = store.types
    path = tmp_path / "flight.bag"
    with Writer(path) as w:
        odom = w.add_connection(odom_topic(0), ODOM_TYPE, typestore=store)
        cloud = w.add_connection(cloud_topic(0), CLOUD_TYPE, typestore=store)
        for k in range(N_ODOM):
            sec, nsec = divmod(int(round(s["t"][k] * 1e9)), 10**9)
            hdr = T["std_msgs/msg/Header"](
                seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="world"
            )
            x, y, z = s["pos"][k]
            qw, qx, qy, qz = s["quat"][k]
            msg = T[ODOM_TYPE](
                header=hdr,
                child_frame_id="quad0",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x, y, z),
                        orientation=T["geometry_msgs/msg/Quaternion"](qx, qy, qz, qw),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=T["geometry_msgs/msg/Vector3"](*s["vel"][k]),
                        angular=T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                    ),
                    covariance=np.zeros(36),
                ),
            )
            w.write(odom, int(round(s["t"][k] * 1e9)), store.serialize_ros1(msg, ODOM_TYPE))
        pc = encode_pointcloud2(s["clouds"][0], 1_700_000_000 * 10**9, "quad0")  # ROS 2 message ...
        pc1 = T[CLOUD_TYPE](
            header=T["std_msgs/msg/Header"](seq=0, stamp=pc.header.stamp, frame_id="quad0"),
            **{
                k: getattr(pc, k)
                for k in (
                    "height",
                    "width",
                    "fields",
                    "is_bigendian",
                    "point_step",
                    "row_step",
                    "data",
                    "is_dense",
                )
            },
        )
        w.write(cloud, 1_700_000_000 * 10**9, store.serialize_ros1(pc1, CLOUD_TYPE))  # ... as ROS 1
    log = open_log(path)
    assert log.format == "ROS 1 bag" and log.drone_ids() == [0]
    o = log.odometry(0)
    assert (
        np.array_equal(o.pos, s["pos"])
        and np.array_equal(o.quat, s["quat"])
        and np.array_equal(o.vel, s["vel"])
    )
    ((t, pts),) = log.clouds(0).load()
    assert t == 1_700_000_000 and np.array_equal(pts, s["clouds"][0])


def test_sqlite3_rosbag2_is_read(tmp_path, truth):
    store, s = make_typestore(), truth[1]
    with Rosbag2Writer(tmp_path / "sq", version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conn = w.add_connection(cloud_topic(1), CLOUD_TYPE, typestore=store)
        for c in range(3):
            ns = int(round(s["cloud_t"][c] * 1e9))
            w.write(conn, ns, store.serialize_cdr(encode_pointcloud2(s["clouds"][c], ns, "q1"), CLOUD_TYPE))
    log = open_log(tmp_path / "sq")
    assert (
        "sqlite3" in log.format
        and [np.array_equal(p, s["clouds"][i]) for i, (_, p) in enumerate(log.clouds(1))] == [True] * 3
    )


# --- damaged MCAP ----------------------------------------------------------------------------------


def expected_after_damage(data: bytes, keep) -> dict[str, int]:
    """Messages per topic in the chunks for which keep(start, end) holds."""
    spans, topics = chunk_spans(data)
    counts: dict[str, int] = {}
    for start, end, cids in spans:
        if keep(start, end):
            for cid in cids:
                counts[topics[cid]] = counts.get(topics[cid], 0) + 1
    return counts


@pytest.mark.parametrize("where", ["50%", "90%", "inside a chunk"])
def test_truncated_mcap_recovers_complete_chunks(tmp_path, log_dir, truth, where):
    data = mcap_of(log_dir).read_bytes()
    spans, _ = chunk_spans(data)
    if where == "inside a chunk":
        start, end, _ = spans[len(spans) // 3]
        cut = (start + end) // 2
    else:
        cut = int(len(data) * int(where[:-1]) / 100)
    damaged = damaged_copy(log_dir, tmp_path / "cut", data[:cut])
    log, caught = open_quietly(damaged)
    trunc = [str(w.message) for w in caught if w.category is LogTruncatedWarning]
    assert len(trunc) == 1 and "cut short" in trunc[0] and f"of {cut:,} bytes" in trunc[0] and "%" in trunc[0]
    assert any("metadata.yaml lists" in str(w.message) for w in caught)  # the message loss, counted
    expected = expected_after_damage(data, lambda s, e: e <= cut)
    for d in DRONES:
        o = log.odometry(d)
        k = expected[odom_topic(d)]
        assert 0 < k < N_ODOM and len(o) == k
        assert np.array_equal(o.pos, truth[d]["pos"][:k]) and o.stamp_ns.tolist() == [
            seconds_to_ns(t) for t in truth[d]["t"][:k]
        ]
        clouds = log.clouds(d).load()
        assert len(clouds) == expected.get(cloud_topic(d), 0)
        assert all(np.array_equal(p, ref) for (_, p), ref in zip(clouds, truth[d]["clouds"], strict=False))
    with pytest.raises(LogFormatError, match="cut short.*strict"):
        open_log(damaged, strict=True)


def test_truncated_bare_mcap_without_metadata(tmp_path, log_dir):
    data = mcap_of(log_dir).read_bytes()
    (tmp_path / "f.mcap").write_bytes(data[: len(data) // 2])
    log, caught = open_quietly(tmp_path / "f.mcap")
    assert [w.category for w in caught] == [LogTruncatedWarning] and len(log.odometry(0)) > 0
    # A killed recorder leaves a folder without metadata.yaml: still readable, and said so.
    (tmp_path / "killed").mkdir()
    (tmp_path / "killed" / "killed_0.mcap").write_bytes(data[: len(data) // 2])
    log2, caught2 = open_quietly(tmp_path / "killed")
    assert any("no metadata.yaml" in str(w.message) for w in caught2) and len(log2.odometry(0)) == len(
        log.odometry(0)
    )


def test_cut_inside_first_chunk_leaves_no_topics(tmp_path, log_dir):
    data = mcap_of(log_dir).read_bytes()
    log, caught = open_quietly(damaged_copy(log_dir, tmp_path / "c", data[:200]))
    assert caught and not log.topics
    with pytest.raises(LogFormatError, match="no topic /quad0/lidar_slam/odom"):
        log.odometry(0)


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_flipped_byte_is_caught_by_crc(tmp_path, truth, compression):
    src = write_log(tmp_path / "src", truth, compression=compression)
    intact = mcap_of(src).read_bytes()
    spans, _ = chunk_spans(intact)
    start, end, _ = spans[len(spans) // 2]
    data = bytearray(intact)
    data[end - 100] ^= 0x40  # inside the chunk's compressed records
    log, caught = open_quietly(damaged_copy(src, tmp_path / "flip", bytes(data)))
    bad = [str(w.message) for w in caught if w.category is LogCorruptionWarning]
    assert len(bad) == 1 and "1 damaged chunk" in bad[0] and f"byte {start:,}" in bad[0]
    if compression == "none":  # nothing but the CRC can see it (zstd may notice first)
        assert "CRC mismatch" in bad[0]
    expected = expected_after_damage(intact, lambda s, e: s != start)
    for d in DRONES:
        o = log.odometry(d)
        assert len(o) == expected[odom_topic(d)] < N_ODOM
        # the originals minus exactly the damaged chunk's messages
        kept = np.isin([seconds_to_ns(t) for t in truth[d]["t"]], o.stamp_ns)
        assert np.array_equal(o.pos, truth[d]["pos"][kept]) and np.all(np.diff(o.t) > 0)


def test_garbage_in_the_middle_is_skipped(tmp_path, log_dir):
    data = mcap_of(log_dir).read_bytes()
    spans, _ = chunk_spans(data)
    at = spans[len(spans) // 2][1]  # between two chunks: insert 2 kB of junk there
    junk = np.random.default_rng(5).integers(0, 256, 2048).astype(np.uint8).tobytes()
    log, caught = open_quietly(damaged_copy(log_dir, tmp_path / "g", data[:at] + junk + data[at:]))
    msgs = [str(w.message) for w in caught if w.category is LogCorruptionWarning]
    assert any("unparseable region" in m for m in msgs)
    assert len(log.odometry(0)) >= N_ODOM - 10  # at most the message index / chunk around the junk is lost


def test_not_mcap_and_empty_files(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"hello world, not a log")
    with pytest.raises(LogFormatError, match="not a flight log .* starts with b'hello wo'"):
        open_log(tmp_path / "x.mcap")
    (tmp_path / "e.mcap").write_bytes(b"")
    with pytest.raises(LogFormatError, match="empty"):
        open_log(tmp_path / "e.mcap")
    (tmp_path / "d").mkdir()
    with pytest.raises(LogFormatError, match="not a rosbag2 folder"):
        open_log(tmp_path / "d")


# --- content problems -------------------------------------------------------------------------------


def test_missing_drone_topic_names_it(tmp_path, truth):
    log = open_log(write_log(tmp_path / "partial", truth, skip_odom=(2,)))
    with pytest.raises(LogFormatError) as err:
        log.odometry(2)
    text = str(err.value)
    assert "/quad2/lidar_slam/odom" in text and "/quad0/lidar_slam/odom [nav_msgs/msg/Odometry]" in text
    with pytest.raises(LogFormatError, match="/quad7/cloud_registered_body"):
        log.clouds(7)


def test_unsorted_and_duplicate_stamps_are_repaired(tmp_path):
    stamps = [1.0, 1.01, 1.03, 1.02, 1.04, 1.04, 1.00, 1.05]  # 1.02 and 1.00 late; 1.04 and 1.00 repeated
    with LogWriter(tmp_path / "s") as w:
        for i, t in enumerate(stamps):
            w.write_odometry(0, t, [i, 0, 0], [1, 0, 0, 0], [0, 0, 0], log_time=2 + i * 0.01)
            # i + 1: an all-zero point is a no-return and is dropped
            w.write_cloud(0, t, np.full((3, 3), i + 1, np.float32), log_time=2 + i * 0.01)
    log = open_log(tmp_path / "s")
    with pytest.warns(LogStampWarning, match=r"2 message\(s\) arrived out of .* and 2 repeated"):
        o = log.odometry(0)
    np.testing.assert_allclose(o.t, [1.0, 1.01, 1.02, 1.03, 1.04, 1.05])
    assert o.pos[:, 0].tolist() == [0, 1, 3, 2, 4, 7]  # for a repeated stamp the first received is kept
    assert np.all(np.diff(o.log_time) != 0)
    with pytest.warns(LogStampWarning):
        stream = log.clouds(0)
    assert [int(p[0, 0]) - 1 for _, p in stream] == [0, 1, 3, 2, 4, 7]
    np.testing.assert_allclose(stream.t, o.t)


# --- CLI -------------------------------------------------------------------------------------------


def test_cli_summary_and_errors(tmp_path, log_dir, capsys):
    assert main([str(log_dir)]) == 0
    out = capsys.readouterr().out
    assert "drones:   0, 1, 2" in out and f"{odom_topic(1)}" in out and str(N_ODOM) in out
    (tmp_path / "notes.txt").write_text("not a log\n")
    for bad in (tmp_path / "notes.txt", tmp_path / "missing"):
        assert main([str(bad)]) == 2
        captured = capsys.readouterr()
        assert (
            captured.err.count("\n") == 1 and captured.err.startswith("error: ") and str(bad) in captured.err
        )
    data = mcap_of(log_dir).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    assert main([str(tmp_path / "cut.mcap")]) == 0
    assert "warning: LogTruncatedWarning" in capsys.readouterr().out
    assert main([str(tmp_path / "cut.mcap"), "--strict"]) == 2
    assert "strict" in capsys.readouterr().err


def test_cli_as_module(tmp_path):
    (tmp_path / "bad.bin").write_bytes(b"\x00" * 64)
    proc = subprocess.run(
        [sys.executable, "-m", "psto_mj.sim2real.logio", str(tmp_path / "bad.bin")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("error:") and proc.stderr.count("\n") == 1


def test_header_helper_rejects_out_of_range_stamp():
    with pytest.raises(ValueError, match="int32"):
        header_msg(2**40 * 10**9, "x")


def test_rosbags_written_mcap_without_crc(tmp_path, truth):
    """rosbags writes one uncompressed chunk with CRC 0: read it; after damage keep the records before it."""
    store, s = make_typestore(), truth[0]
    with Rosbag2Writer(tmp_path / "rb", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(cloud_topic(0), CLOUD_TYPE, typestore=store)
        for c in range(N_CLOUD):
            ns = seconds_to_ns(s["cloud_t"][c])
            w.write(conn, ns, store.serialize_cdr(encode_pointcloud2(s["clouds"][c], ns, "q0"), CLOUD_TYPE))
    log, caught = open_quietly(tmp_path / "rb")
    assert not caught and len(log.clouds(0)) == N_CLOUD
    f = mcap_of(tmp_path / "rb")
    data = bytearray(f.read_bytes())
    mid, n = len(data) // 2, 12_000  # spans record headers (junk inside one payload is undetectable)
    data[mid : mid + n] = np.random.default_rng(9).integers(0, 256, n).astype(np.uint8).tobytes()
    f.write_bytes(bytes(data))
    log, caught = open_quietly(tmp_path / "rb")
    assert any("has no CRC" in str(w.message) for w in caught if w.category is LogCorruptionWarning)
    clouds = log.clouds(0).load()
    assert 0 < len(clouds) < N_CLOUD
    assert all(np.array_equal(p, ref) for (_, p), ref in zip(clouds[:-1], s["clouds"], strict=False))
