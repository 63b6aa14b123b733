"""Heuristic pursuers on hand-built observations: the formulas of docs/baselines.md, checked by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from psto_mj.geometry import yaw_quat
from psto_mj.perception.psto import DEFAULT_CONFIG, encode
from psto_mj.policies import make_controller
from psto_mj.policies.base import lidar_obstacles
from psto_mj.policies.heuristics import (
    PARAMS,
    AngelaniPursuer,
    APFParams,
    APFPursuer,
    HoverController,
    JanosovParams,
    JanosovPursuer,
    RepulsionParams,
    flat_params,
    params_from_flat,
)
from psto_mj.tasks.config import TaskConfig
from psto_mj.validation import ConfigError

V_MAX = 0.8


def observation(
    pursuers: list[tuple[float, float]],
    evader: tuple[float, float] | None,
    *,
    yaws: list[float] | None = None,
    vels: list[tuple[float, float]] | None = None,
    evader_vel: tuple[float, float] = (0.0, 0.0),
    lidar: list[np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """An observation dict as the task builds it: exact estimates, optional body-frame LiDAR points."""
    n = len(pursuers)
    yaws = yaws or [0.0] * n
    vels = vels or [(0.0, 0.0)] * n
    own = np.array([[x, y, 1.0, vx, vy, 0.0] for (x, y), (vx, vy) in zip(pursuers, vels)])
    ev = np.full((n, 7), np.nan)
    if evader is not None:
        ev[:] = [evader[0], evader[1], 1.0, evader_vel[0], evader_vel[1], 0.0, 1.0]
    proprio = np.zeros((n, 12))
    proprio[:, :4] = yaw_quat(np.array(yaws))
    psto = np.zeros((n, 2, DEFAULT_CONFIG.rows, DEFAULT_CONFIG.cols), np.float32)
    for i, pts in enumerate(lidar or []):
        psto[i] = encode(pts, None, None)
    return {
        "teammate_est": np.repeat(own[None], n, axis=0),
        "evader_est": ev,
        "proprio": proprio,
        "psto": psto,
    }


def controller(cls, n: int = 1, **kwargs):
    c = cls(**kwargs)
    c.reset(TaskConfig(num_pursuers=n, num_obstacles=0, evader_speed=1.0))
    return c


def box_face(x: float, half_width: float = 0.2, z: float = -0.02) -> np.ndarray:
    """Points of a flat face at body-frame x, spanning |y| <= half_width, at height z (row 1)."""
    y = np.linspace(-half_width, half_width, 41)
    return np.stack([np.full_like(y, x), y, np.full_like(y, z)], axis=-1)


def test_lidar_obstacles_finds_a_box_and_drops_wall_and_drones():
    wall = np.array([[8.9 * math.cos(a), 8.9 * math.sin(a), -0.1] for a in np.linspace(0.5, 2.5, 50)])
    mate = box_face(-2.0, half_width=0.1)  # a teammate 2 m behind
    channel = encode(np.vstack([box_face(3.0), wall, mate]), None, None)[0]
    pts = lidar_obstacles(channel, DEFAULT_CONFIG, np.zeros(2), 0.0, np.array([[-2.0, 0.0]]), 9.0)
    assert pts.shape == (1, 2)
    # The nearest return of the face is its centre, 3.0001 m away (2 cm below the LiDAR), placed
    # at the centre of its 3-degree column: azimuth 0 is a column edge, so 1.5 degrees off.
    r = math.hypot(3.0, 0.02)
    np.testing.assert_allclose(np.abs(pts[0]), r * np.array([math.cos(0.0262), math.sin(0.0262)]), atol=2e-3)


def test_lidar_obstacles_follow_the_heading():
    channel = encode(box_face(3.0), None, None)[0]
    pts = lidar_obstacles(channel, DEFAULT_CONFIG, np.array([1.0, 1.0]), math.pi / 2, np.zeros((0, 2)), 9.0)
    np.testing.assert_allclose(pts[0], [1.0, 4.0], atol=0.1)  # 3 m ahead of a drone facing +y


def test_lidar_obstacles_drop_clusters_narrower_than_min_width():
    # A 0.4 m box face 3 m ahead spans 4 columns; a lone spurious return 0.5 m to the left, one.
    spike = np.array([[0.0, 0.5, -0.02]])
    channel = encode(np.vstack([box_face(3.0), spike]), None, None)[0]
    args = (channel, DEFAULT_CONFIG, np.zeros(2), 0.0, np.zeros((0, 2)), 9.0)
    every = lidar_obstacles(*args)
    assert len(every) == 2
    np.testing.assert_allclose(every[np.argmin(np.linalg.norm(every, axis=1))], [0.0, 0.5], atol=0.02)
    wide = lidar_obstacles(*args, min_width=2)
    assert wide.shape == (1, 2)
    assert np.linalg.norm(wide[0]) == pytest.approx(3.0, abs=0.01)
    assert lidar_obstacles(*args, min_width=4).shape == (1, 2)
    assert lidar_obstacles(*args, min_width=5).shape == (0, 2)


def test_a_heuristic_with_min_width_ignores_a_lone_return():
    # The spurious return 0.4 m to the side repels plain APF; with min_width 2 it flies as in
    # an empty scan.
    spike = [np.array([[0.0, 0.4, -0.02]])]
    target = (5.0, 0.0)
    empty = controller(APFPursuer).act(observation([(0.0, 0.0)], target))
    plain = controller(APFPursuer).act(observation([(0.0, 0.0)], target, lidar=spike))
    params = APFParams(repulsion=RepulsionParams(min_width=2))
    filtered = controller(APFPursuer, params=params).act(observation([(0.0, 0.0)], target, lidar=spike))
    assert np.linalg.norm(plain - empty) > 0.1
    np.testing.assert_allclose(filtered, empty, atol=1e-12)
    assert params_from_flat("apf", {"repulsion.min_width": 2}).repulsion.min_width == 2
    for bad in (0, 1.5):
        with pytest.raises(ConfigError, match="min_width must be an integer in"):
            RepulsionParams(min_width=bad)


@pytest.mark.parametrize("yaw, expected", [(0.0, (V_MAX, 0.0)), (math.pi / 2, (0.0, -V_MAX))])
def test_apf_flies_straight_at_the_evader_in_the_heading_frame(yaw, expected):
    c = controller(APFPursuer)
    cmd = c.act(observation([(0.0, 0.0)], (5.0, 0.0), yaws=[yaw]))
    np.testing.assert_allclose(cmd[0], expected, atol=1e-9)


def test_apf_slides_past_an_obstacle_that_cancels_the_attraction():
    c = controller(APFPursuer)
    # A face 0.5 m ahead (0.18 m clearance past the rotor tips): repulsion beats attraction.
    cmd = c.act(observation([(0.0, 0.0)], (5.0, 0.0), lidar=[box_face(0.5)]))[0]
    assert np.linalg.norm(cmd) == pytest.approx(V_MAX)
    # Along the face: perpendicular to the repulsion from the face's nearest LiDAR point, which
    # sits at a column centre 1.5 degrees off the x axis, so at most that much towards the face.
    assert cmd[0] <= V_MAX * math.sin(math.radians(1.5)) + 1e-9
    assert abs(cmd[1]) > 0.99 * V_MAX


def test_janosov_aims_at_the_predicted_interception_point():
    c = controller(JanosovPursuer, params=JanosovParams(c_v=0.0))
    # tau = d / v_p = 4 / 0.8 = 5 s (= tau_max): x_hat = e + u(v_e) v_p tau = (4, 4).
    cmd = c.act(observation([(0.0, 0.0)], (4.0, 0.0), evader_vel=(0.0, 1.0)))[0]
    np.testing.assert_allclose(cmd, V_MAX * np.array([1.0, 1.0]) / math.sqrt(2), atol=1e-9)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_janosov_friction_sign_damps_or_amplifies_relative_velocity(sign):
    """Damping (+1, the default) turns the chaser against its own sideways drift; the public
    code's sign (-1) turns it further into the drift."""
    c = controller(JanosovPursuer, params=JanosovParams(c_v=2.0, damping_sign=sign))
    cmd = c.act(observation([(0.0, 0.0)], (2.0, 0.0), vels=[(0.0, 0.8)]))[0]
    # friction = sign (v_e - v_i) / d^2 = sign (0, -0.2); direction = u((1, 0) + 2 friction).
    np.testing.assert_allclose(cmd, V_MAX * np.array([1.0, -0.4 * sign]) / math.hypot(1.0, 0.4), atol=1e-9)


def test_janosov_wall_ramp_pulls_inwards_near_the_boundary():
    c = controller(JanosovPursuer, params=JanosovParams(c_v=0.0))
    far = c.act(observation([(0.0, 0.0)], (0.0, 5.0)))[0]
    near_wall = c.act(observation([(8.8, 0.0)], (8.8, 5.0)))[0]
    assert far[0] == pytest.approx(0.0, abs=1e-9)
    assert near_wall[0] < -0.3 * V_MAX  # the ramp is at full strength 8.7 m out


def test_angelani_spreads_two_pursuers_symmetrically():
    c = controller(AngelaniPursuer, n=2)
    cmd = c.act(observation([(0.0, 0.5), (0.0, -0.5)], (6.0, 0.0)))
    assert cmd[0, 1] > 0.2 and cmd[1, 1] < -0.2  # repelled from each other
    np.testing.assert_allclose(cmd[0], cmd[1] * [1, -1], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(cmd, axis=1), V_MAX)


def test_without_an_evader_estimate_the_last_command_is_kept():
    c = controller(APFPursuer)
    first = c.act(observation([(0.0, 0.0)], None))
    np.testing.assert_array_equal(first, 0.0)
    chase = c.act(observation([(0.0, 0.0)], (0.0, 4.0)))
    np.testing.assert_array_equal(c.act(observation([(0.0, 0.0)], None)), chase)


@pytest.mark.parametrize("name", ["apf", "angelani", "janosov", "pincer"])
def test_commands_respect_the_speed_limit_on_random_scenes(name):
    rng = np.random.default_rng(7)
    c = make_controller(name)
    c.reset(TaskConfig(num_pursuers=3, num_obstacles=0, evader_speed=1.0))
    for _ in range(200):
        pursuers = [tuple(rng.uniform(-8, 8, 2) / math.sqrt(2)) for _ in range(3)]
        obs = observation(
            pursuers,
            tuple(rng.uniform(-6, 6, 2)),
            yaws=list(rng.uniform(-math.pi, math.pi, 3)),
            vels=[tuple(rng.uniform(-0.8, 0.8, 2)) for _ in range(3)],
            evader_vel=tuple(rng.uniform(-1.5, 1.5, 2)),
            lidar=[box_face(float(rng.uniform(0.4, 4.0))) for _ in range(3)],
        )
        cmd = c.act(obs)
        assert cmd.shape == (3, 2) and np.isfinite(cmd).all()
        assert np.linalg.norm(cmd, axis=1).max() <= V_MAX + 1e-9


def test_hover_returns_zeros():
    c = controller(HoverController, n=2)
    np.testing.assert_array_equal(c.act(observation([(0.0, 0.0), (1.0, 0.0)], (3.0, 0.0))), 0.0)


@pytest.mark.parametrize("name", ["apf", "angelani", "janosov", "pincer", "lookahead"])
def test_heuristics_close_on_a_slow_evader_in_a_real_episode(name, closest_approach):
    d0, closest, outcome = closest_approach(make_controller(name), steps=60)
    assert outcome in ("running", "capture")
    assert closest < d0 - 0.5


def test_with_perception_off_heuristics_see_the_true_boxes():
    """Exact states and no LiDAR (the protocol of an ideal-sensing study): the obstacles a heuristic
    repels from are the nearest points of the real boxes, not nothing."""
    from psto_mj.policies.base import pursuer_views
    from psto_mj.tasks import make_env

    env = make_env(2, 6, 1.0, seed=3, perception=False)
    ts = env.reset()
    cfg = env.task.config
    half = cfg.arena.obstacle_size / 2
    centres = env.task.obstacles.reshape(-1, 2)
    for view, pos in zip(pursuer_views(ts.observation, cfg), env.task.state.pos[:2, :2]):
        expected = np.clip(pos, centres - half, centres + half)  # nearest point of each box
        in_range = np.linalg.norm(expected - pos, axis=1) <= cfg.lidar.r_max
        expected, boxes = expected[in_range], centres[in_range]
        assert len(view.obstacles) == len(expected) > 0
        np.testing.assert_allclose(view.obstacles, expected, atol=1e-5)  # global_state is float32
        # each point lies on its box's boundary: one coordinate at a face
        on_face = np.isclose(np.abs(view.obstacles - boxes).max(axis=1), half, atol=1e-5)
        assert on_face.all()


def test_parameters_from_json_and_from_a_tuning_file_reach_the_formulas(tmp_path):
    """``janosov@{...}`` and ``janosov@FILE`` build the controller with those parameters: with the
    friction turned up, the command is the hand-computed one of the friction test above."""
    obs = observation([(0.0, 0.0)], (2.0, 0.0), vels=[(0.0, 0.8)])
    expected = V_MAX * np.array([1.0, -0.4]) / math.hypot(1.0, 0.4)
    inline = make_controller('janosov@{"c_v": 2.0}')
    file = tmp_path / "tuned.json"
    file.write_text(json.dumps({"format": 1, "controllers": {"janosov": {"params": {"c_v": 2.0}}}}))
    for c in (inline, make_controller(f"janosov@{file}")):
        c.reset(TaskConfig(num_pursuers=1, num_obstacles=0, evader_speed=1.0))
        np.testing.assert_allclose(c.act(obs)[0], expected, atol=1e-9)
    default = controller(JanosovPursuer)
    assert not np.allclose(default.act(obs)[0], expected)


def test_flat_parameters_round_trip_and_bad_ones_are_named():
    for name, cls in PARAMS.items():
        flat = flat_params(cls())
        assert flat_params(params_from_flat(name, flat)) == flat
    assert params_from_flat("apf", {"repulsion.rho0": 1.5}).repulsion.rho0 == 1.5
    with pytest.raises(ValueError, match="no parameter 'rho0'.*repulsion.rho0"):
        params_from_flat("apf", {"rho0": 1.5})
    with pytest.raises(ConfigError, match="spacing_radius must be a finite number > 0"):
        make_controller('apf@{"spacing_radius": -1}')
    with pytest.raises(ValueError, match="not valid JSON"):
        make_controller("apf@{oops")
    with pytest.raises(ValueError, match="takes no parameters"):
        make_controller('hover@{"a": 1}')
    with pytest.raises(ValueError, match="unreadable"):
        make_controller("apf@/no/such/file.json")


def test_heading_to_world_undoes_world_to_heading_per_drone():
    """The vectorised rotation the flight stack and the diagnostics use, against the heuristics'
    own world-to-heading one, drone by drone."""
    from psto_mj.geometry import heading_to_world
    from psto_mj.policies.base import world_to_heading

    rng = np.random.default_rng(4)
    v, yaw = rng.normal(size=(5, 2)), rng.uniform(-math.pi, math.pi, 5)
    back = np.array([world_to_heading(w, y) for w, y in zip(heading_to_world(v, yaw), yaw, strict=True)])
    np.testing.assert_allclose(back, v, atol=1e-12)
    np.testing.assert_allclose(heading_to_world([1.0, 0.0], math.pi / 2), [0.0, 1.0], atol=1e-12)
