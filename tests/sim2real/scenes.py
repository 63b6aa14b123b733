"""The logs of the sim-to-real regression suite (``tests/sim2real/data``), and how each was made.

* ``sim_episode`` -- recorded from simulation: 2 pursuers (janosov) + evader, 9 obstacles, 1.6 m/s,
  seed 4, 100 policy steps (10 s), ideal link, LiDAR noise on.
* ``static`` -- hand-made: hovering drones and a few known body-frame points (:data:`STATIC_POINTS`).
* ``delays`` -- hand-made, moving drones among pillars: 20 Hz odometry received 40-120 ms after its
  stamp (so some messages arrive out of order), 10 Hz clouds stamped 30 ms after the odometry grid,
  epoch-like stamps, arena centre (1, -0.5).
* ``drops`` -- the same flight with messages missing: pursuer 1's odometry for 1.5 s (longer than the
  tracker's max_age), the evader's for 0.8 s, a quarter of pursuer 0's clouds.
* ``missing_teammate`` -- the same flight replayed as a team 0, 1, 3: drone 1 logged odometry only
  (no cloud), drone 3 logged nothing.
* ``swarm_lio2``, ``fast_lio``, ``marsim``, ``mocap_yaml`` -- the ``delays`` flight in other topic
  profiles (:func:`write_profile_logs`).

All are deterministic: ``python tests/sim2real/bless.py --logs`` rewrites them identically.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from psto_mj.geometry import quat_to_mat, yaw_quat
from psto_mj.sim2real.logio import LogWriter
from psto_mj.sim2real.recorder import cloud_fields
from psto_mj.sim2real.schema import CLOUD_TYPE, cloud_topic, header_msg, make_typestore, seconds_to_ns
from psto_mj.tasks.lidar import LIDAR_OFFSET

DATA = Path(__file__).with_name("data")
POLICY = DATA / "policy_seed0.onnx"
POLICY_CFG = {"hidden_dims": [32, 16], "activation": "elu", "encoder": {"channels": [4, 8]}}
"""A small actor (97 kB as ONNX) from seed 0: deterministic, and independent of the shipped policy."""

# --- static scene -------------------------------------------------------------------------------

STATIC_T0, STATIC_FRAMES = 100.0, 11
STATIC_POSES = {  # drone id -> (position, yaw in degrees); pursuers 0 and 1, evader 2
    0: ((0.0, 0.0, 1.0), 0.0),
    1: ((3.0, 1.0, 1.0), 90.0),
    2: ((-4.0, 2.0, 1.5), 0.0),
}
STATIC_POINTS = {  # sensor-frame points of each pursuer's cloud (the log holds them + LIDAR_OFFSET)
    0: np.array(
        [
            [4.0, 0.2, 0.1],  # two points in one cell: the nearer one counts
            [5.0, 0.25, 0.12],
            [-2.0, -2.0, 0.5],
            [0.5, 3.0, -0.2],
            [12.0, 0.0, 0.5],  # beyond r_max: dropped
            [1.0, 1.0, 3.0],  # above the field of view: dropped
        ]
    ),
    1: np.array([[2.0, -1.0, 0.3], [-3.0, 0.4, 0.05], [0.2, -6.0, 1.0]]),
}


def write_static(path: Path) -> Path:
    """Hovering drones, constant clouds, no delays, 1 s at 10 Hz."""
    with LogWriter(path, chunk_size=1 << 14, overwrite=True) as w:
        for k in range(STATIC_FRAMES):
            t = STATIC_T0 + 0.1 * k
            for d, (pos, yaw) in STATIC_POSES.items():
                w.write_odometry(d, t, np.array(pos), yaw_quat(np.radians(yaw)), np.zeros(3), np.zeros(3))
            for d, pts in STATIC_POINTS.items():
                w.write_cloud(d, t, pts + LIDAR_OFFSET, extra_fields=cloud_fields(pts))
    return path


# --- moving scene: pillars, circling pursuers, a straight-flying evader ---------------------------

EPOCH = 1_700_000_000.0
DURATION, ODOM_DT, CLOUD_DT, CLOUD_LAG = 4.0, 0.05, 0.1, 0.03
CENTER = np.array([1.0, -0.5])
PILLARS = np.array([[3.0, 2.0], [-2.0, -3.0], [-1.0, 3.5], [4.5, -3.0]]) + CENTER


def pose(drone: int, t: float) -> tuple[np.ndarray, ...]:
    """(pos, quat, vel_world, omega_body) of a drone at t s after the start of the moving scene."""
    if drone == 2:  # the evader: a straight line at 0.6 m/s
        p = np.array([-4.0 + 0.5 * t, 3.0 - 0.3 * t, 1.1])
        return p + [*CENTER, 0], yaw_quat(np.arctan2(-0.3, 0.5)), np.array([0.5, -0.3, 0.0]), np.zeros(3)
    r, w, ph = {0: (3.0, 0.3, 0.0), 1: (2.0, -0.25, np.pi)}[drone]
    a = ph + w * t
    p = np.array([CENTER[0] + r * np.cos(a), CENTER[1] + r * np.sin(a), 1.0 + 0.1 * np.sin(t)])
    v = np.array([-r * w * np.sin(a), r * w * np.cos(a), 0.1 * np.cos(t)])
    return p, yaw_quat(a + np.sign(w) * np.pi / 2), v, np.array([0.0, 0.0, w])


def pillar_cloud(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Sensor-frame points on the pillar faces that look at the drone, within 10 m."""
    rot = quat_to_mat(quat)
    origin = pos + rot @ LIDAR_OFFSET
    pts = []
    for c in PILLARS:
        facing = np.arctan2(origin[1] - c[1], origin[0] - c[0])
        ang = facing + np.radians(np.arange(-60, 61, 15))
        for z in np.arange(0.25, 2.5, 0.25):
            pts.append(
                np.stack([c[0] + 0.2 * np.cos(ang), c[1] + 0.2 * np.sin(ang), np.full(ang.shape, z)], 1)
            )
    world = np.concatenate(pts)
    sensor = (world - origin) @ rot  # R^T (p - o), row-wise
    return sensor[np.linalg.norm(sensor, axis=1) < 10.0]


def moving_events(*, delays: bool = True, drops: bool = False, missing: bool = False, seed: int = 0) -> list:
    """(log time, stamp, kind, drone) of every message of the moving scene, in receive order."""
    rng = np.random.default_rng(seed)
    events = []  # drone 3 of the missing_teammate team never appears
    for k in range(int(round(DURATION / ODOM_DT)) + 1):
        t = k * ODOM_DT
        for d in (0, 1, 2):
            if drops and ((d == 1 and 1.5 <= t < 3.0) or (d == 2 and 2.0 <= t < 2.8)):
                continue
            lag = 0.04 + rng.uniform(0.0, 0.08) if delays else 0.0
            events.append((t + lag, t, "odom", d))
    for k in range(int(round((DURATION - CLOUD_LAG) / CLOUD_DT)) + 1):
        t = CLOUD_LAG + k * CLOUD_DT
        for d in (0, 1):
            if missing and d == 1:
                continue  # drone 1 logged no cloud
            if drops and d == 0 and k > 0 and rng.random() < 0.25:
                continue
            events.append((t + 0.02, t, "cloud", d))
    events.sort(key=lambda e: (e[0], e[1], e[2], e[3]))
    return events


def write_moving(
    path: Path, events: list, *, layout: str = "plain", order: np.ndarray | None = None, chunk: int = 1 << 14
) -> Path:
    """Write ``events`` (in ``order`` if given: storage order need not be receive order).

    ``layout``: ``plain`` (float32 x y z + intensity, tag, line), ``exotic`` (big-endian float64 z y x
    after a float32 intensity, padded: decodes to the same points), ``no_z`` (no z field: undecodable).
    """
    store = make_typestore()
    with LogWriter(path, chunk_size=chunk, overwrite=True) as w:
        for idx in order if order is not None else range(len(events)):
            log_time, t, kind, d = events[idx]
            p, q, v, om = pose(d, t)
            if kind == "odom":
                w.write_odometry(d, EPOCH + t, p, q, v, om, log_time=EPOCH + log_time)
                continue
            pts = pillar_cloud(p, q)
            if layout == "plain":
                w.write_cloud(d, EPOCH + t, pts + LIDAR_OFFSET, EPOCH + log_time, cloud_fields(pts))
            else:
                msg = _odd_cloud(pts + LIDAR_OFFSET, seconds_to_ns(EPOCH + t), layout, store)
                w.write_message(cloud_topic(d), CLOUD_TYPE, msg, seconds_to_ns(EPOCH + log_time))
    return path


def _odd_cloud(body: np.ndarray, stamp_ns: int, layout: str, store) -> object:
    """A PointCloud2 in a layout no driver default uses (see :func:`write_moving`)."""
    names = ["intensity", "z", "y", "x"] if layout == "exotic" else ["intensity", "x", "y"]
    dt = np.dtype({"names": names, "formats": [">f4"] + [">f8"] * (len(names) - 1),
                   "offsets": [0, 8, 16, 24][: len(names)], "itemsize": 40})  # fmt: skip
    rec = np.zeros(len(body), dt)
    rec["intensity"] = 1.0
    for axis, name in enumerate("xyz"):
        if name in names:
            rec[name] = body[:, axis].astype(np.float32)  # the values a float32 driver would give
    pf = store.types["sensor_msgs/msg/PointField"]
    fields = [
        pf(name=n, offset=dt.fields[n][1], datatype=7 if n == "intensity" else 8, count=1) for n in names
    ]
    return store.types[CLOUD_TYPE](
        header=header_msg(stamp_ns, "body", store), height=1, width=len(body), fields=fields,
        is_bigendian=True, point_step=40, row_step=40 * len(body),
        data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=True,
    )  # fmt: skip


# --- the simulated episode and the fixed policy -----------------------------------------------------

SIM_ARGS = {"num_pursuers": 2, "num_obstacles": 9, "evader_speed": 1.6, "seed": 4}
SIM_STEPS = 100


def record_sim(path: Path, controller: str = "janosov", steps: int = SIM_STEPS) -> object:
    """Record the simulated episode; returns the :class:`~psto_mj.sim2real.recorder.Recording`."""
    from psto_mj.policies import make_controller
    from psto_mj.sim2real.recorder import record_episode
    from psto_mj.tasks import make_env

    env = make_env(**SIM_ARGS, **{"link.enabled": False, "episode_steps": steps})
    shutil.rmtree(path, ignore_errors=True)
    return record_episode(env, make_controller(controller), path, seed=SIM_ARGS["seed"])


def write_policy(path: Path = POLICY) -> Path:
    """The fixed test policy: a small untrained actor from seed 0, exported to ONNX."""
    import warnings

    import torch

    from psto_mj.policies.learned import LearnedPolicy, build_actor

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "untrained actor": that is the point here
        policy = LearnedPolicy.untrained(0)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        policy.actor = build_actor(POLICY_CFG, policy.psto, policy.max_speed).eval()
    policy.actor_cfg = POLICY_CFG
    return policy.export_onnx(path)


def write_all(data: Path = DATA) -> None:
    """Regenerate every committed log (and the policy)."""
    data.mkdir(parents=True, exist_ok=True)
    write_policy(data / POLICY.name)
    record_sim(data / "sim_episode")
    write_static(data / "static")
    write_moving(data / "delays", moving_events())
    write_moving(data / "drops", moving_events(drops=True))
    write_moving(data / "missing_teammate", moving_events(missing=True))
    write_profile_logs(data)


# --- the moving scene in other topic profiles ------------------------------------------------------------
#
# The `delays` flight written in each profile's names and conventions: replayed with the matching flags
# it must give the `delays` numbers back (tests/sim2real/test_profiles.py), and each has its own golden.
#
# * ``swarm_lio2/uav{0,1,2}`` -- real Swarm-LIO2 drones: one bag per drone, bare topics, world-frame
#   twist, body-frame clouds, the LiDAR's translation in /tf_static (body ``quad{i}_aft_mapped``).
# * ``fast_lio/uav{0,1,2}`` -- FAST-LIO style: ``/Odometry`` with a REP-105 body-frame twist,
#   ``/cloud_registered_body``; ``uav1`` in sqlite3 storage.
# * ``marsim`` -- one log, ``/quad_{i}/...`` names, world twist, no evader topic.
# * ``mocap_yaml`` -- a YAML profile (``profile.yaml``) with custom names per drone and the evader as a
#   motion-capture ``PoseStamped`` in its own log.

MOCAP_TOPIC = "/vrpn_client_node/evader/pose"
MOCAP_YAML = """\
# A lab rig: custom odometry names per drone, one log each; the evader from motion capture.
name: lab-rig
odom: /state_estimation/odom
cloud: /lidar/points_body
twist_frame: world
lidar_offset: [0.0, 0.0, 0.09]
drones:
  0: {log: uav0}
  1: {log: uav1, odom: /uav1/state_estimation/odom}
  2: {log: mocap, pose: /vrpn_client_node/evader/pose}
"""


def _profile_writer(path: Path, storage: str = "mcap") -> LogWriter:
    return LogWriter(path, chunk_size=1 << 14, overwrite=True, storage=storage)


def write_profile_flight(
    folder: Path,
    logs: dict[int, str] | str,
    odom: str,
    cloud: str,
    *,
    twist: str = "world",
    sqlite3: tuple[str, ...] = (),
    tf: bool = False,
    evader: str | None = "odom",
    clock_offset: dict[str, tuple[float, float]] | None = None,
) -> Path:
    """The `delays` events in other names: ``logs`` maps drone -> log name (or one name for all);
    ``odom`` / ``cloud`` are patterns (``{i}``); ``twist`` world or body; ``sqlite3`` the logs stored
    as sqlite3 (the others MCAP); ``evader`` odom, pose or None; ``clock_offset`` log name -> (added to
    header stamps, added to receive times), s: a log recorded with a wrong clock."""
    from psto_mj.sim2real.schema import topic_of

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    names = logs if isinstance(logs, dict) else {d: logs for d in (0, 1, 2)}
    writers = {
        n: _profile_writer(folder / n, "sqlite3" if n in sqlite3 else "mcap") for n in set(names.values())
    }
    t0 = EPOCH + moving_events()[0][1]
    if tf:
        for d in (0, 1):
            tr = [(f"quad{d}_aft_mapped", f"quad{d}_lidar", LIDAR_OFFSET, np.array([1.0, 0, 0, 0]))]
            writers[names[d]].write_tf_static(t0, tr)
    for log_time, t_true, kind, d in moving_events():
        w = writers[names[d]]
        p, q, v, om = pose(d, t_true)
        ds, dr = (clock_offset or {}).get(names[d], (0.0, 0.0))
        t, log_time = t_true + ds, log_time + dr
        if kind == "cloud":
            pts = pillar_cloud(p, q)
            w.write_cloud(d, EPOCH + t, pts + LIDAR_OFFSET, EPOCH + log_time, cloud_fields(pts),
                          topic=topic_of(cloud, d), frame_id=f"quad{d}_aft_mapped")  # fmt: skip
        elif d == 2 and evader == "pose":
            w.write_pose(MOCAP_TOPIC, EPOCH + t, p, q, EPOCH + log_time)
        elif d != 2 or evader == "odom":
            vel = quat_to_mat(q).T @ v if twist == "body" else v
            w.write_odometry(d, EPOCH + t, p, q, vel, om, log_time=EPOCH + log_time,
                             topic=topic_of(odom, d), child_frame_id=f"quad{d}_aft_mapped")  # fmt: skip
    for w in writers.values():
        w.close()
    return folder


def write_profile_logs(data: Path = DATA) -> None:
    """The four profile cases (see above)."""
    per_drone = {0: "uav0", 1: "uav1", 2: "uav2"}
    write_profile_flight(
        data / "swarm_lio2", per_drone, "/lidar_slam/odom", "/cloud_registered_body", tf=True
    )
    write_profile_flight(
        data / "fast_lio", per_drone, "/Odometry", "/cloud_registered_body", twist="body", sqlite3=("uav1",)
    )
    write_profile_flight(
        data / "marsim", "flight", "/quad_{i}/lidar_slam/odom", "/quad_{i}/cloud_registered_body", evader=None
    )
    folder = data / "mocap_yaml"
    # drone 1 has its own odometry name (the YAML says so); the others take the profile's default
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    tmp = write_profile_flight(
        folder / "_parts", {0: "uav0", 1: "uav1", 2: "mocap"}, "/state_estimation/odom", "/lidar/points_body",
        evader="pose",
    )  # fmt: skip
    for name in ("uav0", "mocap"):
        shutil.move(str(tmp / name), folder / name)
    shutil.rmtree(tmp)
    write_profile_flight(folder / "_d1", {0: "x", 1: "uav1", 2: "x"}, "/uav1/state_estimation/odom",
                         "/lidar/points_body", evader=None)  # fmt: skip
    shutil.move(str(folder / "_d1" / "uav1"), folder / "uav1")
    shutil.rmtree(folder / "_d1")
    (folder / "profile.yaml").write_text(MOCAP_YAML)
