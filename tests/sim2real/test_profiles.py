"""Topic profiles, several logs, twist frames, extrinsics, no evader, clocks: replayed by the CLI."""

from __future__ import annotations

import warnings
from pathlib import Path

import bless
import numpy as np
import pytest
import scenes

from psto_mj.geometry import yaw_quat
from psto_mj.sim2real.conventions import Extrinsic, twist_warning
from psto_mj.sim2real.logio import Odometry
from psto_mj.sim2real.profiles import PROFILES, get_profile, load_profile, parse_log_args

DATA = scenes.DATA
UAVS = [str(DATA / "swarm_lio2" / u) for u in bless.UAVS]
FAST = [str(DATA / "fast_lio" / u) for u in bless.UAVS]
FIXED = [*bless.FIXED, "--quiet", "--arena-center", "1,-0.5"]


def replay(tmp_path: Path, argv: list[str]) -> tuple[int, dict | None, str]:
    """Run the CLI in-process: (exit code, the arrays, stderr)."""
    import contextlib
    import io

    from psto_mj.sim2real.replay import main

    out, err = tmp_path / "out.npz", io.StringIO()
    with (
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("always")
        code = main([*argv, *FIXED, "--out", str(out)])
    return code, bless.load(out) if code == 0 else None, err.getvalue()


@pytest.fixture(scope="module")
def delays() -> dict:
    return bless.load(bless.golden_path("delays"))


@pytest.mark.parametrize("case", ["swarm_lio2", "fast_lio", "mocap_yaml"])
def test_the_same_flight_in_other_profiles_replays_to_the_same_numbers(case, delays, tmp_path):
    """Per-drone bags with /tf_static; a REP-105 body twist with a sqlite3 bag; a YAML profile with a
    motion-capture evader: each gives back the one-log `delays` replay (and matches its own golden)."""
    code, err = bless.replay_case(case, tmp_path / "o.npz")
    assert code == 0, err
    new = bless.load(tmp_path / "o.npz")
    assert bless.differences(new, delays) == []
    assert bless.differences(new, bless.load(bless.golden_path(case))) == []
    assert "TwistConventionWarning" not in err and "ExtrinsicWarning" not in err


def test_no_evader_runs_with_teammates_only_and_says_so(tmp_path):
    code, err = bless.replay_case("marsim", tmp_path / "o.npz")
    assert code == 0 and "NoEvaderWarning" in err and "teammates only" in err
    with np.load(tmp_path / "o.npz") as z:
        assert int(z["evader"]) == -1 and z["valid"].all() and not z["evader_observed"].any()
        intent = z["psto"][:, :, 1]
        assert (intent <= 0).all() and (intent < 0).any()  # teammates' repulsion only, no evader
        assert '"profile": "marsim"' in str(z["info"])


@pytest.mark.parametrize(
    "logs, flags, fits",
    [
        (FAST, ["--topics", "fast-lio", "--lidar-offset", "0,0,0.09", "--twist-frame", "world"], "body"),
        (UAVS, ["--topics", "swarm-lio2", "--extrinsics-from-tf", "--twist-frame", "body"], "world"),
    ],
)
def test_twist_check_catches_the_wrong_convention_both_ways(logs, flags, fits, tmp_path, delays):
    code, out, err = replay(tmp_path, [*logs, *bless.TEAM, *flags])
    assert code == 0
    lines = [x for x in err.splitlines() if "TwistConventionWarning" in x]
    assert len(lines) == 3  # one per drone
    assert all(f"pass --twist-frame {fits}" in x and "off the differentiated pose" in x for x in lines)
    assert bless.differences(out, delays)  # read the wrong way, the numbers differ


def test_twist_check_says_when_the_twist_is_zero():
    t = np.arange(50) * 0.05
    pos = np.stack([0.8 * t, np.zeros_like(t), np.ones_like(t)], axis=1)
    odom = Odometry("/Odometry", t, (t * 1e9).astype(np.int64), t, pos, np.tile(yaw_quat(0.3), (50, 1)),
                    np.zeros((50, 3)), np.zeros((50, 3)))  # fmt: skip
    text = twist_warning(odom, "body", "fast-lio profile")
    assert "twist is zero while the pose moves at 0.80 m/s" in text
    moving = Odometry(*[getattr(odom, f) for f in ("topic", "t", "stamp_ns", "log_time", "pos", "quat")],
                      np.tile([0.8, 0, 0], (50, 1)), np.zeros((50, 3)))  # fmt: skip
    assert twist_warning(moving, "world", "x") is None
    assert "pass --twist-frame world" in twist_warning(moving, "body", "x")  # yaw 0.3 rad: 0.24 m/s off


def test_real_profile_without_an_extrinsic_warns_naming_the_flags(tmp_path, delays):
    code, out, err = replay(tmp_path, [*UAVS, *bless.TEAM, "--topics", "swarm-lio2"])
    assert code == 0
    (line,) = [x for x in err.splitlines() if "ExtrinsicWarning" in x]
    assert "using zero" in line and "--lidar-offset" in line and "--extrinsics-from-tf" in line
    assert "profile swarm-lio2" in line
    assert bless.differences(out, delays)  # the LiDAR is 9 cm off now


def test_extrinsic_values_and_rotation():
    e = Extrinsic.from_values([0.1, 0.0, 0.05, 0.0, 0.0, 90.0], "flag")
    np.testing.assert_allclose(e.matrix @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)
    pts = np.array([[1.0, 2.0, 3.0]], np.float32)
    np.testing.assert_allclose(e.to_sensor(pts, "lidar"), [[-2.0, 1.0, 3.0]], atol=1e-6)
    np.testing.assert_allclose(e.to_sensor(pts, "body"), [[0.9, 2.0, 2.95]], atol=1e-6)
    with pytest.raises(ValueError, match="Extrinsic.values must be 3 numbers"):
        Extrinsic.from_values([1.0, 2.0], "flag")
    with pytest.raises(ValueError, match="Extrinsic.rotation must be a unit quaternion"):
        Extrinsic((0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0))


def skewed_clock_replay(tmp_path: Path, offsets: dict) -> tuple[int, str, list[str]]:
    """The swarm_lio2 flight with some logs' clocks off (log -> (stamps, receive times) s); the refusal
    (exit code, stderr) and the argv that replays it."""
    folder = scenes.write_profile_flight(
        tmp_path / "skewed", {0: "uav0", 1: "uav1", 2: "uav2"}, "/lidar_slam/odom", "/cloud_registered_body",
        tf=True, clock_offset=offsets,
    )  # fmt: skip
    argv = [
        *(str(folder / u) for u in bless.UAVS),
        *bless.TEAM,
        "--topics",
        "swarm-lio2",
        "--extrinsics-from-tf",
    ]
    code, _, err = replay(tmp_path, argv)
    return code, err, argv


def test_clock_disagreement_is_refused_and_aligned(tmp_path, delays):
    code, err, argv = skewed_clock_replay(tmp_path, {"uav1": (86_400.0, 86_400.0)})
    last = err.strip().splitlines()[-1]
    assert code == 2 and "clocks disagree" in last and "--align-clocks" in last
    assert "drone 0:" in last and "drone 1:" in last and "+86400.000 s" in last
    code, out, err = replay(tmp_path, [*argv, "--align-clocks"])
    assert code == 0 and "--align-clocks: shifted" in err
    assert bless.differences(out, delays) == []  # the logs started together: alignment is exact


def test_recorder_clock_off_by_a_day_is_refused_then_aligned(tmp_path):
    code, err, argv = skewed_clock_replay(tmp_path, {"uav2": (0.0, 86_400.0)})
    assert code == 2 and "receive times are +86400" in err and "--align-clocks" in err
    code, out, err = replay(tmp_path, [*argv, "--align-clocks"])
    assert code == 0 and out["evader_observed"].any() and np.isfinite(out["action"][out["valid"]]).all()


@pytest.mark.parametrize(
    "argv, needles",
    [
        ([UAVS[0], *bless.TEAM, "--topics", "swarm-lio2"], ["bare topic names", "3 logs", "ID=PATH"]),
        (UAVS[:2] + bless.TEAM + ["--topics", "swarm-lio2"], ["2 logs for 3 drones", "profile swarm-lio2"]),
        (
            [str(DATA / "delays"), *bless.TEAM, "--topics", "marsim"],
            ["profile marsim", "/quad_2/lidar_slam/odom", "/quad0/lidar_slam/odom [nav_msgs/msg/Odometry]"],
        ),
        (
            [f"0={UAVS[0]}", f"1={UAVS[1]}", "--pursuers", "0,1", "--evader", "2", "--topics", "swarm-lio2"],
            ["evader (drone 2): no log", "drones with a log: 0, 1", "Omit --evader"],
        ),
        ([str(DATA / "delays"), "--pursuers", "0,1", "--evader", "7"], ["drone ids in this log: 0, 1, 2"]),
        (
            [*FAST, *bless.TEAM, "--topics", "fast-lio", "--extrinsics-from-tf"],
            ["no /tf_static", "--lidar-offset"],
        ),
        ([f"0={UAVS[0]}", UAVS[1], "--pursuers", "0,1", "--topics", "swarm-lio2"], ["as ID=PATH or none"]),
        ([str(DATA / "delays"), *bless.TEAM, "--topics", "nonesuch"], ["swarm-lio2-sim, swarm-lio2, marsim"]),
    ],
)
def test_errors_name_what_is_there(argv, needles, tmp_path):
    code, _, err = replay(tmp_path, argv)
    last = err.strip().splitlines()[-1]
    assert code == 2 and last.startswith("error:"), err
    for needle in needles:
        assert needle in last, (needle, last)


def test_profiles_and_yaml(tmp_path):
    assert [p for p, v in PROFILES.items() if v.per_drone_logs] == ["swarm-lio2", "fast-lio"]
    assert get_profile("marsim").entry(3).odom == "/quad_3/lidar_slam/odom"
    prof = load_profile(DATA / "mocap_yaml" / "profile.yaml")
    assert (
        prof.entry(1).odom == "/uav1/state_estimation/odom" and prof.entry(0).odom == "/state_estimation/odom"
    )
    assert prof.entry(2).pose == scenes.MOCAP_TOPIC and prof.entry(2).odom is None
    assert Path(prof.entry(0).log) == DATA / "mocap_yaml" / "uav0"
    bad = tmp_path / "bad.yaml"
    bad.write_text("odom: /x\ncolour: red\n")
    with pytest.raises(ValueError, match=r"bad.yaml: unknown key\(s\) \['colour'\]; allowed"):
        load_profile(bad)
    bad.write_text("drones:\n  0: {twist_frame: sideways}\n")
    with pytest.raises(ValueError, match="drones.0: DroneTopics.twist_frame must be 'world' or 'body'"):
        load_profile(bad)
    with pytest.raises(FileNotFoundError, match="built-in profiles"):
        get_profile(tmp_path / "missing.yaml")
    assert parse_log_args(["0=a", "2=b"]) == ([], {0: "a", 2: "b"})
    assert parse_log_args(["a", "b"]) == (["a", "b"], {})
