"""Record a simulated episode, replay it: the simulation's own PSTO tensors and actions come back."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scenes

from psto_mj.policies.learned import LearnedPolicy
from psto_mj.sim2real.logio import open_log
from psto_mj.sim2real.pointcloud import pointcloud2_fields
from psto_mj.sim2real.recorder import Recording, main, record_episode
from psto_mj.sim2real.replay import Boundary, replay_log
from psto_mj.tasks import make_env
from psto_mj.viz.recording import EpisodeRerun

STEPS = 25


def record(tmp_path, name: str, start_time: float = 0.0, **overrides) -> tuple[Recording, object]:
    """An ideal-link episode driven by the fixed test policy, with a rerun recording alongside."""
    env = make_env(2, 3, 1.2, seed=3, **{"link.enabled": False, "episode_steps": STEPS, **overrides})
    viz = EpisodeRerun(tmp_path / f"{name}.rrd", env.task)
    try:
        rec = record_episode(
            env,
            LearnedPolicy(scenes.POLICY),
            tmp_path / name,
            seed=3,
            start_time=start_time,
            callback=lambda e, ts, a: viz.log_step(e.task, ts, a),
        )
    finally:
        viz.close()
    return rec, tmp_path / name


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    return record(tmp_path_factory.mktemp("roundtrip"), "noisy")


def assert_same(replayed, rec: Recording) -> None:
    t = len(rec.t)
    assert len(replayed) == t and replayed.valid.all()
    np.testing.assert_allclose(replayed.t - rec.t[0], rec.t - rec.t[0], atol=1e-6)
    # LiDAR values differ only by the float32 rounding of adding and removing the LiDAR offset.
    np.testing.assert_allclose(replayed.psto[:, :, 0], rec.psto[:, :, 0], atol=1e-5, rtol=0)
    np.testing.assert_array_equal(replayed.psto[:, :, 1], rec.psto[:, :, 1])
    np.testing.assert_allclose(replayed.proprio, rec.proprio, atol=1e-6, rtol=0)
    np.testing.assert_allclose(replayed.action[: t - 1], rec.action, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(replayed.evader_observed.any(axis=1), rec.evader_observed.any(axis=1))


def test_round_trip_with_lidar_noise(noisy):
    rec, log = noisy
    assert rec.result.steps == STEPS and np.abs(rec.action).max() > 0
    replayed = replay_log(log, [0, 1], 2, scenes.POLICY, boundary=None, fusion="ideal")
    assert_same(replayed, rec)


def test_round_trip_with_the_injected_wall(tmp_path):
    """Without LiDAR noise, the injected wall coincides with the simulated one: same PSTO again.

    Epoch stamps, which float seconds cannot hold to the nanosecond, still align onto the sim's clock.
    """
    rec, log = record(tmp_path, "exact", start_time=1_700_000_000.0, **{"lidar.noise": False})
    replayed = replay_log(log, [0, 1], 2, scenes.POLICY, boundary=Boundary(), fusion="ideal")
    assert_same(replayed, rec)


def test_recorded_log_follows_the_schema(noisy):
    rec, log = noisy
    flight = open_log(log)
    assert flight.drone_ids() == [0, 1, 2]
    assert flight.topics["/quad0/cloud_registered_body"].count == STEPS + 1
    assert flight.topics["/quad2/lidar_slam/odom"].count == int(rec.evader_observed.any(axis=1).sum())
    frames = list(flight.clouds(0).frames())
    assert frames[0].frame_id == "quad0" and frames[0].points.dtype == np.float32
    _, msg = next(flight.messages("/quad0/cloud_registered_body"))
    fields = pointcloud2_fields(msg, ("x", "y", "z", "intensity", "tag", "line"))
    assert fields["line"].dtype == np.uint8 and fields["intensity"].dtype == np.float32


def test_kalman_replay_of_an_ideal_log_matches_on_lidar_and_proprio(noisy):
    """The default (Kalman) fusion smooths teammates and evader; LiDAR and proprioception are unaffected."""
    rec, log = noisy
    replayed = replay_log(log, [0, 1], 2, scenes.POLICY, boundary=None)
    np.testing.assert_allclose(replayed.psto[:, :, 0], rec.psto[:, :, 0], atol=1e-5, rtol=0)
    np.testing.assert_allclose(replayed.proprio[:, :, :10], rec.proprio[:, :, :10], atol=1e-6, rtol=0)


def test_recorder_cli(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["--controller", "janosov", "--pursuers", "2", "--obstacles", "3", "--evader-speed", "1.2"]
    assert (
        main([*args, "--seed", "0", "--out", str(out), "--steps", "5", "--sim-out", str(tmp_path / "s.npz")])
        == 0
    )
    text = capsys.readouterr().out
    assert "6 steps" in text and "--fusion ideal" in text
    assert open_log(out).topics["/quad1/lidar_slam/odom"].count == 6
    with np.load(tmp_path / "s.npz") as z:
        assert z["psto"].shape == (6, 2, 2, 6, 120) and z["action"].shape == (5, 2, 2)
    with pytest.raises(SystemExit) as exc:
        main([*args[:2], "--pursuers", "7", "--out", str(tmp_path / "bad")])
    assert exc.value.code == 2
    assert main([*args, "--out", str(out), "--steps", "5"]) == 2  # exists: refuses to overwrite
    assert "exists" in capsys.readouterr().err


def test_lossy_link_recording_warns(tmp_path):
    env = make_env(2, 0, 1.0, seed=0, episode_steps=3)
    with pytest.warns(UserWarning, match="lossy link"):
        record_episode(env, LearnedPolicy(scenes.POLICY), tmp_path / "lossy", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        replayed = replay_log(tmp_path / "lossy", [0, 1], 2, scenes.POLICY)
    assert len(replayed) == 4 and replayed.valid.all()


# --- real-drone layout: one bare-topic bag per drone, body-frame twist, a rotated LiDAR in /tf_static ---

LIDAR_ROTATION = (10.0, -25.0, 40.0)  # roll, pitch, yaw in degrees: a LiDAR mounted tilted and turned


def test_round_trip_through_per_drone_bags_with_body_twist_and_a_rotated_lidar(tmp_path):
    """Write the simulated episode as real Swarm-LIO2 drones would (one bag per drone, bare topics), with
    a REP-105 body-frame twist and clouds in a rotated LiDAR frame whose extrinsic is in /tf_static;
    replay with --twist-frame body --extrinsics-from-tf: the simulation's own PSTO and actions come back."""
    from psto_mj.geometry import quat_to_mat, rpy_quat
    from psto_mj.sim2real.logio import LogWriter
    from psto_mj.tasks.lidar import LIDAR_OFFSET

    rot_q = rpy_quat(*np.radians(LIDAR_ROTATION))
    rot = quat_to_mat(rot_q)
    writers = {d: LogWriter(tmp_path / f"uav{d}", chunk_size=1 << 16) for d in (0, 1, 2)}
    for d in (0, 1):
        writers[d].write_tf_static(0.0, [(f"quad{d}_aft_mapped", f"quad{d}_livox", LIDAR_OFFSET, rot_q)])

    def on_step(env, ts, action) -> None:
        task = env.task
        t, state = task.step_count * task.config.control_dt, task.state

        def odom(d: int) -> None:
            v_body = quat_to_mat(state.quat[d]).T @ state.vel[d]  # REP-105: twist in child_frame_id
            body = f"quad{d}_aft_mapped"
            w = writers[d]
            w.write_odometry(d, t, state.pos[d], state.quat[d], v_body, state.omega[d],
                             topic="/lidar_slam/odom", child_frame_id=body)  # fmt: skip

        for d in (0, 1):
            odom(d)
            # Sensor-frame points (body axes at the LiDAR) seen from the rotated LiDAR: R^T p.
            lidar = (task.perception.clouds[d].astype(np.float64) @ rot).astype(np.float32)
            writers[d].write_cloud(d, t, lidar, topic="/cloud_registered_body", frame_id=f"quad{d}_livox")
        if np.asarray(task.perception.evader_observed).any():
            odom(2)

    env = make_env(2, 3, 1.2, seed=3, **{"link.enabled": False, "episode_steps": STEPS})
    rec = record_episode(env, LearnedPolicy(scenes.POLICY), tmp_path / "sim", seed=3, callback=on_step)
    for w in writers.values():
        w.close()
    logs = [tmp_path / f"uav{d}" for d in (0, 1, 2)]
    replayed = replay_log(
        logs, [0, 1], 2, scenes.POLICY, boundary=None, fusion="ideal", topics="swarm-lio2",
        twist_frame="body", extrinsics_from_tf=True,
    )  # fmt: skip
    assert replayed.info["cloud_frames"] == {"0": "lidar", "1": "lidar"}
    np.testing.assert_allclose(replayed.info["extrinsics"]["0"]["rotation"], rot_q, atol=1e-12)
    t = len(rec.t)
    assert len(replayed) == t and replayed.valid.all()
    np.testing.assert_allclose(replayed.psto[:, :, 0], rec.psto[:, :, 0], atol=2e-5, rtol=0)  # float32 R R^T
    np.testing.assert_allclose(replayed.psto[:, :, 1], rec.psto[:, :, 1], atol=1e-6, rtol=0)
    np.testing.assert_allclose(replayed.proprio, rec.proprio, atol=1e-6, rtol=0)
    np.testing.assert_allclose(replayed.action[: t - 1], rec.action, atol=1e-5, rtol=0)
    np.testing.assert_array_equal(replayed.evader_observed.any(axis=1), rec.evader_observed.any(axis=1))
