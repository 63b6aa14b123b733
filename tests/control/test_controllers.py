"""Flight physics of models/quadrotor.xml under the cascaded controllers, with numbers."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from psto_mj.control.controllers import (
    GRAVITY,
    AirframeParams,
    CascadedController,
    ControllerConfig,
    at_speed_limit,
    clip_speed,
)
from psto_mj.tasks.quadrotor import ANGULAR_DRAG, LINEAR_DRAG, model_path

MASS = AirframeParams().mass


def standalone(drag: bool = True):
    model = mujoco.MjModel.from_xml_path(model_path())
    if drag:
        model.dof_damping[:3] = LINEAR_DRAG
        model.dof_damping[3:] = ANGULAR_DRAG
    data = mujoco.MjData(model)
    data.qpos[2] = 1.0
    return model, data


def fly(model, data, controller, seconds, command=None, start=0.0):
    """Fly ``seconds``; from ``start`` on, command body-frame ``command``. Returns a log array
    with columns t, x, y, z, vx, vy, vz, total thrust."""
    rows = []
    for _ in range(int(round(seconds / model.opt.timestep))):
        if command is not None and data.time >= start - 1e-9:
            controller.set_velocity(np.asarray(command, dtype=float)[None])
        controller.step_mujoco_arrays(data.qpos, data.qvel, data.ctrl)
        mujoco.mj_step(model, data)
        rows.append((data.time, *data.qpos[:3], *data.qvel[:3], data.actuator_force.sum()))
    return np.array(rows)


def make_controller(model, **cfg):
    c = CascadedController(1, model.opt.timestep, config=ControllerConfig(**cfg))
    c.reset(1.0, 0.0)
    c.bind_mujoco_layout([0], [0], [0])
    return c


def test_model_mass_and_actuators():
    model, _ = standalone()
    assert model.body_mass[1] == pytest.approx(MASS)
    assert model.nu == 4
    np.testing.assert_allclose(model.actuator_ctrlrange, [[0, 13]] * 4)
    np.testing.assert_allclose(np.abs(model.actuator_gear[:, 5]), 0.0201)
    # Diagonal pairs spin the same way, so the yaw torques cancel at equal thrust.
    assert model.actuator_gear[:, 5].sum() == pytest.approx(0.0)
    assert model.site("lidar").pos[2] > 0
    names = {model.sensor(i).name for i in range(model.nsensor)}
    assert {"gyro", "accelerometer", "framequat", "velocimeter"} <= names


def test_hover_thrust_equals_weight():
    model, data = standalone()
    log = fly(model, data, make_controller(model), 4.0)
    thrust = log[-200:, 7].mean()  # last second, after spinning up from stopped motors
    assert thrust == pytest.approx(MASS * GRAVITY, rel=0.01)
    assert abs(log[-1, 3] - 1.0) < 0.03


def test_free_fall_matches_gravity_without_drag():
    model, data = standalone(drag=False)
    data.qpos[2] = 50.0
    t_end = 1.0
    for _ in range(int(t_end / model.opt.timestep)):
        mujoco.mj_step(model, data)  # ctrl = 0: no thrust
    assert data.qpos[2] == pytest.approx(50.0 - 0.5 * GRAVITY * t_end**2, abs=0.03)
    assert data.qvel[2] == pytest.approx(-GRAVITY * t_end, rel=1e-3)


def test_free_fall_with_linear_drag_matches_analytic():
    model, data = standalone(drag=True)
    data.qpos[2] = 50.0
    t_end = 2.0
    for _ in range(int(t_end / model.opt.timestep)):
        mujoco.mj_step(model, data)
    b = LINEAR_DRAG
    v_expected = -(MASS * GRAVITY / b) * (1 - np.exp(-b * t_end / MASS))
    assert data.qvel[2] == pytest.approx(v_expected, rel=2e-3)


def test_motor_lag_matches_time_constant():
    model, data = standalone()
    tau = model.actuator_dynprm[0, 0]
    assert tau == pytest.approx(0.03)
    data.ctrl[:] = 6.0
    steps = int(round(tau / model.opt.timestep))
    for _ in range(steps):
        mujoco.mj_step(model, data)
    # filterexact: act(t) = ctrl (1 - exp(-t / tau)) exactly, 63.2 % at t = tau.
    assert data.act[0] == pytest.approx(6.0 * (1 - np.exp(-1.0)), rel=1e-6)
    for _ in range(4 * steps):
        mujoco.mj_step(model, data)
    assert data.act[0] == pytest.approx(6.0 * (1 - np.exp(-5.0)), rel=1e-6)


def test_velocity_step_response():
    model, data = standalone()
    ctl = make_controller(model)
    data.act[:] = MASS * GRAVITY / 4
    log = fly(model, data, ctl, 8.0, command=(0.8, 0.0), start=2.0)
    after = log[log[:, 0] > 2.0]
    t = after[:, 0] - 2.0
    v = after[:, 4]
    t_07 = t[np.argmax(v >= 0.7)]
    overshoot = (v.max() - 0.8) / 0.8
    assert t_07 < 2.0, f"reached 0.7 m/s after {t_07:.2f} s"
    assert overshoot < 0.15, f"overshoot {overshoot:.1%}"
    assert np.abs(log[:, 3] - 1.0).max() < 0.15
    assert v[-200:].mean() == pytest.approx(0.8, abs=0.03)
    assert np.abs(after[:, 5]).max() < 0.05  # no cross-axis coupling


def test_zero_command_holds_position():
    model, data = standalone()
    ctl = make_controller(model)
    data.act[:] = MASS * GRAVITY / 4
    log = fly(model, data, ctl, 3.0, command=(0.0, 0.0))
    drift = np.linalg.norm(log[:, 1:4] - np.array([0.0, 0.0, 1.0]), axis=1)
    assert drift.max() < 0.15


def test_yaw_follow_mode_turns_towards_command():
    model, data = standalone()
    ctl = make_controller(model, yaw_mode="velocity")
    data.act[:] = MASS * GRAVITY / 4
    ctl.set_velocity(np.array([[0.0, 0.8]]), frame="world")
    for _ in range(int(4.0 / model.opt.timestep)):
        ctl.step_mujoco_arrays(data.qpos, data.qvel, data.ctrl)
        mujoco.mj_step(model, data)
    w, x, y, z = data.qpos[3:7]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    assert yaw == pytest.approx(np.pi / 2, abs=0.05)
    assert data.qvel[1] == pytest.approx(0.8, abs=0.05)


def test_upside_down_recovers_without_nan():
    model, data = standalone()
    ctl = make_controller(model)
    data.qpos[2] = 5.0
    data.qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # rolled by 180 degrees
    for _ in range(int(4.0 / model.opt.timestep)):
        ctl.step_mujoco_arrays(data.qpos, data.qvel, data.ctrl)
        mujoco.mj_step(model, data)
        assert np.isfinite(data.qpos).all() and np.isfinite(data.ctrl).all()
    assert data.qpos[3] ** 2 > 0.95  # upright again (|w| ~ 1)
    assert np.all((data.ctrl >= 0) & (data.ctrl <= 13))


def test_array_api_matches_mujoco_fast_path():
    rng = np.random.default_rng(0)
    n = 5
    pos, vel, omega = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    a, b = CascadedController(n, 0.005), CascadedController(n, 0.005)
    for c in (a, b):
        c.reset(1.0, 0.0)
        c.set_velocity(rng.normal(size=(n, 2)) * 0 + 0.5)
    thrust = a.compute(pos, quat, vel, omega)
    qpos = np.hstack([pos, quat]).ravel()
    qvel = np.hstack([vel, omega]).ravel()
    ctrl = np.zeros(4 * n)
    b.bind_mujoco_layout(np.arange(n) * 7, np.arange(n) * 6, np.arange(n) * 4)
    b.step_mujoco_arrays(qpos, qvel, ctrl)
    np.testing.assert_array_equal(thrust.ravel(), ctrl)
    np.testing.assert_array_equal(a.int_v, b.int_v)


def test_mixer_respects_thrust_limits_under_saturation():
    c = CascadedController(3, 0.005)
    c.reset(1.0, 0.0)
    c.v_ref[:] = 1e6  # absurd command: every limit engages
    quat = np.array([[1.0, 0, 0, 0], [0.0, 1, 0, 0], [0.7071, 0.7071, 0, 0]])
    out = c.compute(np.zeros((3, 3)), quat, np.zeros((3, 3)), np.full((3, 3), 50.0))
    assert np.isfinite(out).all()
    assert np.all(out >= 0) and np.all(out <= AirframeParams().max_rotor_thrust)
    assert c.saturated.all()


def test_clip_speed():
    v = clip_speed(np.array([[5.0, 0.0], [0.3, 0.4], [np.nan, 1.0], [-3.0, 4.0]]), 0.8)
    np.testing.assert_allclose(v[0], [0.8, 0.0])
    np.testing.assert_allclose(v[1], [0.3, 0.4])
    np.testing.assert_allclose(v[2], [0.0, 0.8])
    np.testing.assert_allclose(v[3], [-0.48, 0.64])


def test_at_speed_limit_keeps_the_direction_and_leaves_a_near_stop_alone():
    v = at_speed_limit(np.array([[0.3, 0.4], [5.0, 0.0], [0.03, 0.04], [np.nan, 1.0], [0.0, 0.0]]), 0.8)
    np.testing.assert_allclose(v[0], [0.48, 0.64])  # 0.5 m/s lengthened to 0.8, same heading
    np.testing.assert_allclose(v[1], [0.8, 0.0])
    np.testing.assert_allclose(v[2], [0.03, 0.04])  # 0.05 m/s: under a tenth of the limit
    np.testing.assert_allclose(v[3], [0.0, 0.8])
    np.testing.assert_allclose(v[4], [0.0, 0.0])
    np.testing.assert_allclose(at_speed_limit(np.array([0.03, 0.04]), 0.8, floor=0.05), [0.48, 0.64])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"max_tilt_deg": 90}, "max_tilt_deg"),
        ({"kv_xy": 0}, "kv_xy"),
        ({"yaw_mode": "spin"}, "yaw_mode"),
        ({"k_rate": (1.0, 2.0)}, "k_rate"),
    ],
)
def test_bad_controller_config(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ControllerConfig(**kwargs)
