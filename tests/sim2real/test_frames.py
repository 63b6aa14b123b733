"""Time alignment: frame grid, cloud and own-odometry selection, receive-time gating, evader rule."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import scenes

from psto_mj.geometry import yaw_quat
from psto_mj.sim2real.frames import FrameConfig, FrameStream, MissingTeammateWarning
from psto_mj.sim2real.logio import LogFormatError, LogWriter, open_log

TOL = 1e-6


def quiet_open(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the delayed logs arrive out of stamp order, by design
        return open_log(path)


@pytest.fixture(scope="module")
def delays() -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return list(FrameStream(quiet_open(scenes.DATA / "delays"), [0, 1], 2))


def write_line_log(path: Path, evader_x: np.ndarray, drop_cloud_of: int | None = None) -> Path:
    """Pursuers hover at (0, 0, 1) and (-5, 0, 1); the evader flies along x, one message per frame."""
    with LogWriter(path) as w:
        for k, x in enumerate(evader_x):
            t = 10.0 + 0.1 * k
            for d, p in ((0, (0.0, 0, 1)), (1, (-5.0, 0, 1))):
                w.write_odometry(d, t, np.array(p), yaw_quat(0.0), np.zeros(3))
                if d != drop_cloud_of:
                    w.write_cloud(d, t, np.array([[1.0, 0, 0]]))
            w.write_odometry(2, t, np.array([x, 0, 0.91]), yaw_quat(0.0), np.array([-1.0, 0, 0]))
    return path


def test_frame_grid_starts_at_the_first_common_stamp(delays):
    # Odometry from 0 s, clouds from 0.03 s: frames at 0.03 + 0.1 k, until the last cloud (3.93 s).
    assert len(delays) == 40
    t = np.array([f.t_ns for f in delays]) / 1e9 - scenes.EPOCH
    np.testing.assert_allclose(t, 0.03 + 0.1 * np.arange(40), atol=TOL)
    assert [f.t for f in delays] == [k * 0.1 for k in range(40)]  # the relative clock is the sim's


def test_own_cloud_and_odometry_are_the_newest_at_or_before_the_frame(delays):
    for f in delays:
        tf = f.t_ns / 1e9 - scenes.EPOCH
        np.testing.assert_allclose(f.cloud_age, 0.0, atol=TOL)  # clouds are on the frame grid
        np.testing.assert_allclose(f.odom_age, 0.03, atol=TOL)  # odometry at 0.05 s steps: 30 ms old
        for i in (0, 1):
            p, q, _, _ = scenes.pose(i, round((tf - 0.03) / 0.05) * 0.05)
            np.testing.assert_allclose(f.pos[i], p, atol=1e-9)
            np.testing.assert_allclose(f.quat[i], q, atol=1e-9)
            cloud_t = round((tf - scenes.CLOUD_LAG) / scenes.CLOUD_DT) * scenes.CLOUD_DT + scenes.CLOUD_LAG
            expected = scenes.pillar_cloud(*scenes.pose(i, cloud_t)[:2]).astype(np.float32)
            np.testing.assert_allclose(f.clouds[i], expected, atol=2e-6)  # minus the LiDAR offset


def test_messages_are_usable_only_once_received(delays):
    seen, prev = [], -np.inf
    for f in delays:
        m = f.messages
        assert np.all(m.log_time <= f.t + TOL) and np.all(m.log_time > prev + TOL)
        assert np.all(np.diff(m.log_time) >= 0)  # arrival order
        prev = f.t
        seen += list(zip(m.subject.tolist(), np.round(m.stamp, 6).tolist()))
    assert len(seen) == len(set(seen))  # nothing is delivered twice
    # Some messages arrive after a newer one of the same drone: the filters see them late, as sent.
    stamps = [s for subj, s in seen if subj == 1]
    assert any(b < a for a, b in zip(stamps, stamps[1:]))
    # Everything received by the last frame was delivered (evader messages are all within range here).
    events = scenes.moving_events()
    last = delays[-1].t_ns / 1e9 - scenes.EPOCH
    assert len(seen) == sum(1 for lt, _, kind, d in events if kind == "odom" and lt <= last + TOL)


def test_stamps_on_the_frame_grid_map_to_the_simulators_clock(tmp_path):
    log = open_log(write_line_log(tmp_path / "line", np.full(5, 3.0)))
    fs = FrameStream(log, [0, 1], 2)
    grid = fs.t0_ns + np.arange(200) * fs.period_ns
    assert fs.relative(grid).tolist() == [k * 0.1 for k in range(200)]
    assert fs.relative(grid + 300).tolist() == [k * 0.1 for k in range(200)]  # 0.3 us off: on the grid
    np.testing.assert_allclose(fs.relative(grid[:3] + 50_000_000), [0.05, 0.15, 0.25], atol=1e-12)


def test_evader_observed_within_range_of_a_pursuers_lidar(tmp_path):
    x = np.array([16.0, 12.0, 10.5, 9.0, 6.0, -3.0])
    frames = list(FrameStream(open_log(write_line_log(tmp_path / "line", x)), [0, 1], 2))
    observed = np.array([f.evader_observed for f in frames])
    # LiDAR origins at (0, 0, 1.09) and (-5, 0, 1.09); the evader at z = 0.91.
    dist = np.hypot(x[:, None] - np.array([0.0, -5.0])[None], 0.18)
    np.testing.assert_array_equal(observed, dist <= 10.0)
    delivered = [int((f.messages.subject == 2).sum()) for f in frames]
    assert delivered == observed.any(axis=1).astype(int).tolist()  # seen by nobody: dropped
    custom = list(FrameStream(open_log(tmp_path / "line"), [0, 1], 2, FrameConfig(evader_range=7.0)))
    assert [bool(f.evader_observed.any()) for f in custom] == (dist.min(axis=1) <= 7.0).tolist()


def test_missing_evader_topic_is_an_error_naming_it(tmp_path):
    log = open_log(write_line_log(tmp_path / "line", np.full(3, 3.0)))
    with pytest.raises(LogFormatError, match=r"evader \(drone 5\): no topic /quad5/lidar_slam/odom.*0, 1, 2"):
        FrameStream(log, [0, 1], 5)


def test_missing_teammates_warn_and_strict_refuses(tmp_path):
    log = open_log(write_line_log(tmp_path / "line", np.full(3, 3.0), drop_cloud_of=1))
    with pytest.warns(MissingTeammateWarning) as caught:
        fs = FrameStream(log, [0, 1, 3], 2)
    text = " ".join(str(w.message) for w in caught)
    assert "pursuer 1: no readable /quad1/cloud_registered_body; a teammate only" in text
    assert "pursuer 3: no topic /quad3/lidar_slam/odom" in text and "never heard of" in text
    assert fs.replayed.tolist() == [True, False, False] and fs.heard.tolist() == [True, True, False]
    with pytest.raises(LogFormatError, match="strict mode"):
        FrameStream(log, [0, 1, 3], 2, strict=True)
    with pytest.raises(LogFormatError, match="no pursuer can be replayed"):
        FrameStream(log, [1, 3], 2)


def test_bad_team_and_disjoint_streams(tmp_path):
    log = open_log(write_line_log(tmp_path / "line", np.full(3, 3.0)))
    with pytest.raises(ValueError, match="repeat"):
        FrameStream(log, [0, 0], 2)
    with pytest.raises(ValueError, match="both a pursuer and the evader"):
        FrameStream(log, [0, 2], 2)
    with LogWriter(tmp_path / "disjoint") as w:
        for k in range(3):
            w.write_odometry(0, 1.0 + 0.1 * k, np.zeros(3), yaw_quat(0.0), np.zeros(3))
            w.write_cloud(0, 5.0 + 0.1 * k, np.ones((1, 3)))
            w.write_odometry(2, 1.0 + 0.1 * k, np.zeros(3), yaw_quat(0.0), np.zeros(3))
    with pytest.raises(LogFormatError, match="share no time span"):
        FrameStream(open_log(tmp_path / "disjoint"), [0], 2)
