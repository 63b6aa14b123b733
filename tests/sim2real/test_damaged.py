"""Damaged logs: a generator of mutations of the small regression scenes, and what each must give --
a named error or a tested recovery, never a non-finite number in a valid row, memory that follows the
data whatever the clocks say."""

from __future__ import annotations

import shutil
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import bless
import numpy as np
import pytest
import scenes
from ruamel.yaml import YAML

from psto_mj.geometry import yaw_quat
from psto_mj.sim2real.logio import LogWriter, UnknownMessageTypeError, open_log
from psto_mj.sim2real.pointcloud import decode_pointcloud2, encode_pointcloud2
from psto_mj.sim2real.recorder import cloud_fields
from psto_mj.sim2real.schema import LogFormatError, register_types
from psto_mj.tasks.lidar import LIDAR_OFFSET

Mutation = Callable[[str, int, int, dict], None]
"""mutate(kind, drone, frame, fields) edits the message's fields in place: odometry ``t``, ``log_time``,
``pos``, ``quat``, ``vel``, ``omega``; cloud ``t``, ``log_time``, ``points`` (body frame)."""


def write_static(path: Path, mutate: Mutation | None = None, frames: int = scenes.STATIC_FRAMES) -> Path:
    """The `static` scene (scenes.write_static), each message passed through ``mutate`` first."""
    with LogWriter(path, chunk_size=1 << 14, overwrite=True) as w:
        for k in range(frames):
            t = scenes.STATIC_T0 + 0.1 * k
            for d, (pos, yaw) in scenes.STATIC_POSES.items():
                f = {"t": t, "log_time": t, "pos": np.array(pos), "quat": yaw_quat(np.radians(yaw))}
                f.update(vel=np.zeros(3), omega=np.zeros(3))
                if mutate:
                    mutate("odom", d, k, f)
                w.write_odometry(d, f["t"], f["pos"], f["quat"], f["vel"], f["omega"], log_time=f["log_time"])
            for d, pts in scenes.STATIC_POINTS.items():
                f = {"t": t, "log_time": t, "points": pts + LIDAR_OFFSET}
                if mutate:
                    mutate("cloud", d, k, f)
                w.write_cloud(d, f["t"], f["points"], f["log_time"], cloud_fields(f["points"] - LIDAR_OFFSET))
    return path


def field_value(name: str, value: float, drone: int = 0, frame: int = 5, index: int = 0) -> Mutation:
    """One odometry field entry of one message set to ``value``."""

    def mutate(kind: str, d: int, k: int, f: dict) -> None:
        if kind == "odom" and d == drone and k == frame:
            f[name] = np.array(f[name], np.float64)
            f[name][index] = value

    return mutate


def clock_jump(
    after: int, seconds: float, stamps: bool = True, recv: bool = True, drones=(0, 1, 2)
) -> Mutation:
    def mutate(kind: str, d: int, k: int, f: dict) -> None:
        if k > after and d in drones:
            f["t"] += seconds if stamps else 0.0
            f["log_time"] += seconds if recv else 0.0

    return mutate


@pytest.fixture(scope="module")
def gold() -> dict:
    return bless.load(bless.golden_path("static"))


def assert_finite_where_valid(out: dict) -> None:
    v = out["valid"]
    for key in ("psto", "proprio", "action"):
        assert np.isfinite(out[key][v]).all(), key


@pytest.mark.parametrize("name, index", [("pos", 1), ("quat", 2), ("vel", 0), ("omega", 2)])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_odometry_field_is_dropped_with_a_warning(name, index, value, tmp_path, gold):
    log = write_static(tmp_path / "log", field_value(name, value, drone=0, frame=5, index=index))
    out, err = _replay(tmp_path, log)
    assert (
        "LogValueWarning" in err
        and "non-finite value" in err
        and ("ang_vel" if name == "omega" else name) in err
    )
    assert_finite_where_valid(out)
    assert bless.differences(out, gold) == []  # the hover goes on with the previous message (0.1 s old)
    code, err = bless.replay_case("static", tmp_path / "s.npz", log, ["--strict"])
    assert code == 2 and "strict" in err.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "quat, recovered",
    [([0.0, 0, 0, 0], False), ([2.0, 0, 0, 0], False), ([0.5, 0.5, 0.5, 0.53], False),
     ([1.004, 0, 0, 0], True)],
)  # fmt: skip
def test_quaternions_normalised_within_tolerance_refused_beyond(quat, recovered, tmp_path, gold):
    def mutate(kind: str, d: int, k: int, f: dict) -> None:
        if kind == "odom" and d == 0 and k in (4, 5):
            f["quat"] = np.array(quat, np.float64)

    log = write_static(tmp_path / "log", mutate)
    out, err = _replay(tmp_path, log)
    assert ("quaternion of norm outside 1 +- 0.01" in err) != recovered
    assert_finite_where_valid(out)
    if recovered:  # pursuer 0 flies at yaw 0: (1.004, 0, 0, 0) normalised is the same attitude
        assert bless.differences(out, gold) == []
    else:
        assert bless.differences(out, gold) == []  # dropped: the previous message stands in


@pytest.mark.parametrize("seconds", [600.0, 86_400.0, 5 * 86_400.0])
def test_clock_jump_forward_replays_the_segments(seconds, tmp_path, gold):
    log = write_static(tmp_path / "log", clock_jump(after=5, seconds=seconds))
    tracemalloc.start()
    out, err = _replay(tmp_path, log)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "LogClockWarning" in err and "1 gap(s)" in err and "2 segments" in err
    assert len(out["t"]) == scenes.STATIC_FRAMES and out["valid"].all()  # no frame inside the gap
    assert peak < 200e6, f"{peak / 1e6:.0f} MB"
    np.testing.assert_allclose(out["t"][6] - out["t"][5], seconds + 0.1, atol=1e-6)
    for key in ("psto", "action"):  # the hover replays the same on both sides of the jump
        np.testing.assert_allclose(out[key], gold[key], atol=bless.ATOL[key])


def test_clock_from_1970_that_jumps_to_now(tmp_path):
    def mutate(kind: str, d: int, k: int, f: dict) -> None:
        if k > 5:
            f["t"] += scenes.EPOCH
            f["log_time"] += scenes.EPOCH

    out, err = _replay(tmp_path, write_static(tmp_path / "log", mutate))
    assert "LogClockWarning" in err and len(out["t"]) == scenes.STATIC_FRAMES and out["valid"].all()


def test_one_pursuers_clock_jump_makes_its_frames_stale(tmp_path):
    """Pursuer 1's stamps jump 600 s ahead at 1 s: it is stale (invalid) 2 s later, never NaN-valid."""
    folder = tmp_path / "moving"
    events = [
        (lt + (600.0 if d == 1 and t > 1.0 else 0.0), t + (600.0 if d == 1 and t > 1.0 else 0.0), kind, d)
        for lt, t, kind, d in scenes.moving_events()
    ]
    scenes.write_moving(folder, events)
    code, err = bless.replay_case("delays", tmp_path / "o.npz", folder)
    assert code == 0, err
    out = bless.load(tmp_path / "o.npz")
    with np.load(tmp_path / "o.npz") as z:
        cloud_age, odom_age = z["cloud_age"], z["odom_age"]
    t = out["t"] - scenes.EPOCH
    assert out["valid"][:, 0].all()
    assert out["valid"][t < 3.0, 1].all() and not out["valid"][t > 3.05, 1].any()
    assert (np.maximum(cloud_age, odom_age)[out["valid"]] <= 2.0).all()
    assert_finite_where_valid(out)


def test_receive_clock_jump_is_delivered_at_the_stamp(tmp_path):
    log = write_static(tmp_path / "log", clock_jump(after=5, seconds=86_400.0, stamps=False, drones=(1, 2)))
    out, err = _replay(tmp_path, log)
    assert "receive times more than 5 s off their stamps" in err
    assert out["valid"].all() and out["evader_observed"].all()


def test_huge_and_no_return_points_are_not_obstacles(tmp_path, gold):
    def mutate(kind: str, d: int, k: int, f: dict) -> None:
        if kind == "cloud":
            junk = np.zeros((2 * len(f["points"]) + 3, 3))  # 65 % or more no-returns, as an Ouster scan
            junk[:2] = [[3e38, 0.0, 0.0], [0.0, -3e38, 1.0]]
            f["points"] = np.concatenate([f["points"], junk])

    out, _ = _replay(tmp_path, write_static(tmp_path / "log", mutate))
    assert bless.differences(out, gold) == []
    # With a horizontal offset, (0, 0, 0) would sit 10 cm from the LiDAR inside the field of view.
    clean, _ = _replay(tmp_path, write_static(tmp_path / "clean"), ["--lidar-offset", "0.1,0,0.02"])
    dirty, _ = _replay(tmp_path, write_static(tmp_path / "dirty", mutate), ["--lidar-offset", "0.1,0,0.02"])
    assert bless.differences(dirty, clean) == []


def test_empty_cloud_with_data_is_an_error():
    msg = encode_pointcloud2(np.ones((4, 3), np.float32), 10**9, "b")
    msg.width = 0
    with pytest.raises(LogFormatError, match=r"height=1, width=0 \(no points\) but data has 48 bytes"):
        decode_pointcloud2(msg, context="/quad0/cloud_registered_body")


def _edit_metadata(folder: Path, **changes) -> None:
    meta = folder / "metadata.yaml"
    yaml = YAML(typ="safe")
    data = yaml.load(meta.read_text())
    data["rosbag2_bagfile_information"].update(changes)
    with meta.open("w") as fh:
        yaml.dump(data, fh)


@pytest.mark.parametrize(
    "changes, needle",
    [
        ({"message_count": "many"}, "message_count 'many' is not a count; ignored"),
        ({"compression_mode": "message"}, "the messages are not zstd-compressed; read as uncompressed"),
    ],
)
def test_metadata_lies_are_recovered(changes, needle, tmp_path, gold):
    log = shutil.copytree(scenes.DATA / "static", tmp_path / "log")
    _edit_metadata(log, **changes)
    out, err = _replay(tmp_path, log)
    assert needle in err and "unexpected" not in err
    assert bless.differences(out, gold) == []


def test_unknown_compression_mode_is_a_named_error(tmp_path):
    log = shutil.copytree(scenes.DATA / "static", tmp_path / "log")
    _edit_metadata(log, compression_mode="brotli")
    code, err = bless.replay_case("static", tmp_path / "o.npz", log)
    assert code == 2 and "compression_mode 'brotli' is not one of" in err and "unexpected" not in err


def test_unknown_message_type_is_reported_as_unknown_not_corrupt(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "custom.mcap"
    with path.open("wb") as fh:  # a type whose definition the log does not carry
        w = Writer(fh)
        w.start(profile="ros2")
        sid = w.register_schema(name="lab_msgs/msg/Battery", encoding="", data=b"")
        cid = w.register_channel(topic="/battery", message_encoding="cdr", schema_id=sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00" + np.float32(12.5).tobytes())
        w.finish()
    log = open_log(path)
    with pytest.raises(UnknownMessageTypeError, match=r"lab_msgs/msg/Battery.*register_types") as err:
        list(log.messages("/battery"))
    assert "corrupt" not in str(err.value) and "do not deserialise" not in str(err.value)
    from psto_mj.sim2real import schema

    try:
        register_types({"lab_msgs/msg/Battery": "float32 voltage"})
        ((_, msg),) = list(open_log(path).messages("/battery"))
        assert msg.voltage == pytest.approx(12.5)
    finally:
        schema._EXTRA_TYPES.pop("lab_msgs/msg/Battery", None)
        schema.make_typestore.cache_clear()


def _replay(tmp_path: Path, log: Path, extra: list[str] = ()) -> tuple[dict, str]:
    out = tmp_path / f"{log.name}.npz"
    code, err = bless.replay_case("static", out, log, list(extra))
    assert code == 0, err
    assert "unexpected" not in err
    return bless.load(out), err
