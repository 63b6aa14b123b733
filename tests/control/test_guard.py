"""Collision prevention: the barrier's numbers by hand, and a drone flown at a wall in the task."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.control.guard import GuardConfig, guard_velocity
from psto_mj.models.constants import airframe
from psto_mj.tasks import make_env

ON = GuardConfig(enabled=True, margin=0.1, time_constant=1.0)
NO_BOXES = np.zeros((0, 2))


def guard(v, pos, boxes=NO_BOXES, config=ON, radius=9.0, footprint=0.3, half=0.2, max_speed=0.8):
    return guard_velocity(
        np.array([v], float), np.array([pos], float), boxes, half, radius, footprint, config, max_speed
    )[0]


def test_far_from_every_surface_the_command_passes_unchanged():
    np.testing.assert_allclose(guard([0.8, 0.0], [0.0, 0.0]), [0.8, 0.0])


def test_approach_to_the_wall_is_cut_to_clearance_over_time_constant():
    # At x = 8.2 the footprint (0.3) is 0.5 m from the wall: 0.5 - 0.1 = 0.4 m/s of approach left.
    np.testing.assert_allclose(guard([0.8, 0.0], [8.2, 0.0]), [0.4, 0.0], atol=1e-12)
    # Motion along the wall is untouched; only the radial part is cut.
    np.testing.assert_allclose(guard([0.6, 0.5], [8.2, 0.0]), [0.4, 0.5], atol=1e-12)
    # Moving away is never limited.
    np.testing.assert_allclose(guard([-0.8, 0.0], [8.2, 0.0]), [-0.8, 0.0], atol=1e-12)


def test_inside_the_margin_the_guard_retreats():
    # Clearance 0.05 < margin 0.1: a hover command becomes a 0.05 m/s retreat towards the centre.
    np.testing.assert_allclose(guard([0.0, 0.0], [8.65, 0.0]), [-0.05, 0.0], atol=1e-12)


def test_a_box_face_and_a_box_corner_bound_the_approach_along_their_normals():
    box = np.array([[2.0, 0.0]])  # faces at x = 1.8 and 2.2 (half size 0.2)
    # Centre at x = 1.0: footprint 0.3 leaves 0.5 m; allowed approach 0.4 m/s along +x.
    np.testing.assert_allclose(guard([0.8, 0.0], [1.0, 0.0], box), [0.4, 0.0], atol=1e-12)
    # Diagonal to the corner (1.8, 0.2): normal (-1, 1)/sqrt 2, clearance sqrt(0.5) - 0.3.
    pos = np.array([1.3, 0.7])
    n = (pos - [1.8, 0.2]) / np.linalg.norm(pos - [1.8, 0.2])
    v = guard([0.8, 0.0], pos, box)
    allowed = (np.sqrt(0.5) - 0.3 - 0.1) / 1.0
    assert -(v @ n) == pytest.approx(allowed)
    # The cut is along the normal only: the tangential part of the command survives.
    t = np.array([-n[1], n[0]])
    assert v @ t == pytest.approx(np.array([0.8, 0.0]) @ t)


def test_a_corner_between_two_surfaces_meets_both_bounds_and_the_speed_limit():
    box = np.array([[8.0, 0.75]])  # a box beside the wall: pursuer at (8.0, 0.0) faces both
    v = guard([0.8, 0.8], [8.0, 0.0], box)
    wall_clear = 9.0 - 8.0 - 0.3
    box_clear = (0.75 - 0.2) - 0.3
    assert v[0] <= (wall_clear - 0.1) / 1.0 + 1e-9
    assert v[1] <= (box_clear - 0.1) / 1.0 + 1e-9
    assert np.linalg.norm(v) <= 0.8 + 1e-12


def test_footprint_is_read_from_the_collision_geoms():
    # The rotor discs (radius 0.13) sit at (+-0.14, +-0.18) in the XML, about 0.228 m out (the
    # compiled model places them to within a millimetre of that).
    assert airframe().footprint_radius == pytest.approx(np.hypot(0.14, 0.18) + 0.13, abs=1e-3)


def test_bad_guard_configuration_is_refused():
    with pytest.raises(ValueError, match="time_constant"):
        GuardConfig(time_constant=0.0)
    with pytest.raises(ValueError, match="enabled"):
        GuardConfig(enabled="yes")


def fly_at_the_wall(enabled: bool, steps: int = 250):
    """One pursuer at full speed towards -x; returns the outcome and its closest approach."""
    env = make_env(1, 0, 0.0, seed=0, perception=False, guard={"enabled": enabled})
    env.reset()
    closest = np.inf
    for _ in range(steps):
        ts = env.step(np.array([[-0.8, 0.0]]))
        pos = env.task.state.pos[0, :2]
        closest = min(closest, env.task.config.arena.radius - np.linalg.norm(pos))
        if ts.last():
            break
    return env.task.outcome, closest


def test_the_guard_stops_a_drone_flown_at_the_wall_short_of_it():
    outcome, _ = fly_at_the_wall(False)
    assert outcome == "collision"
    outcome, closest = fly_at_the_wall(True)
    assert outcome == "running"
    footprint, margin = airframe().footprint_radius, GuardConfig().margin
    # It settles near the margin (the velocity loop lags, so a few centimetres inside it).
    assert footprint < closest < footprint + margin + 0.05


def test_two_teammates_closing_each_keep_half_the_allowance():
    pos = np.array([[0.0, 0.0], [1.3, 0.0]])  # 1.3 m apart: clearance 1.3 - 2 x 0.3 = 0.7 m
    v = guard_velocity(np.array([[0.8, 0.0], [-0.8, 0.0]]), pos, NO_BOXES, 0.2, 9.0, 0.3, ON, 0.8)
    np.testing.assert_allclose(v, [[0.3, 0.0], [-0.3, 0.0]], atol=1e-12)  # (0.7 - 0.1) / 2


def test_the_guard_keeps_teammates_flown_at_each_other_apart():
    env = make_env(2, 0, 0.0, seed=0, perception=False, spawn_spread=0.8, guard={"enabled": True})
    env.reset()
    for _ in range(100):  # towards each other, as in the task's collision test
        env.step(np.array([[0.0, 0.8], [0.0, -0.8]]))
    assert env.task.outcome == "running"
    gap = np.linalg.norm(env.task.state.pos[0, :2] - env.task.state.pos[1, :2])
    assert gap > 2 * airframe().footprint_radius
