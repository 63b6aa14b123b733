"""The intercept pincer: its predicted path and intercepts by hand, its roles, and real episodes."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.base import PursuerView
from psto_mj.policies.pincer import STEP, PincerParams, PincerPursuer, intercept, slide_path
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env
from psto_mj.tasks.config import TaskConfig


def test_slide_path_runs_straight_then_slides_along_the_circle_at_constant_speed():
    path = slide_path(np.array([6.0, 0.0]), np.array([1.0, 0.0]), 1.0, 8.0, 60)
    # Straight on for 2 m (20 steps of 0.1 s), then on the circle of radius 8.
    np.testing.assert_allclose(path[:19, 0], 6.0 + STEP * np.arange(1, 20), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(path[20:], axis=1), 8.0, atol=1e-9)
    # On the circle it keeps going round, a little under 0.1 m per step (chords of the arc).
    steps = np.linalg.norm(np.diff(path[25:], axis=0), axis=1)
    assert np.all((steps > 0.09) & (steps <= 0.1 + 1e-12))
    assert np.all(np.diff(np.arctan2(path[25:, 1], path[25:, 0])) != 0)


def test_slide_path_without_a_direction_stays_at_its_start():
    np.testing.assert_array_equal(
        slide_path(np.array([1.0, 2.0]), np.zeros(2), 1.0, 8.0, 3), [[1.0, 2.0]] * 3
    )


def test_intercept_is_the_first_point_reached_no_later_than_the_evader():
    # Evader along +x at 1 m/s from the origin; a pursuer at (5, 3) at 1 m/s, reach 0:
    # sqrt((t - 5)^2 + 9) <= t from t = 3.4 s on, at the point (3.4, 0).
    path = np.stack([np.arange(1, 101) * STEP, np.zeros(100)], axis=1)
    point, t = intercept(path, np.array([5.0, 3.0]), 1.0, 0.0)
    assert t == pytest.approx(3.4)
    np.testing.assert_allclose(point, [3.4, 0.0], atol=1e-12)
    # Too slow to ever get there: the last point, never.
    point, t = intercept(path, np.array([5.0, 30.0]), 0.1, 0.0)
    assert t == np.inf
    np.testing.assert_allclose(point, path[-1])


def view(pos, mates, evader, evader_vel, obstacles=()) -> PursuerView:
    return PursuerView(
        pos=np.array(pos, float),
        vel=np.zeros(2),
        yaw=0.0,
        mates_pos=np.array(mates, float).reshape(-1, 2),
        mates_vel=np.zeros((len(mates), 2)),
        evader_pos=np.array(evader, float),
        evader_vel=np.array(evader_vel, float),
        obstacles=np.array(obstacles, float).reshape(-1, 2),
    )


def test_one_pursuer_blocks_ahead_and_the_other_covers_the_way_back():
    """The evader slides anticlockwise along the wall (at (8, 0), heading +y); pursuer A is ahead
    of it, B behind. Each, from its own view, takes the complementary role."""
    c = PincerPursuer()
    c.reset(TaskConfig(num_pursuers=2, num_obstacles=0, evader_speed=1.6))
    evader, vel = (8.0, 0.0), (0.0, 1.6)
    a, b = (4.0, 5.0), (4.0, -5.0)
    target_a = c.target(view(a, [b], evader, vel))
    target_b = c.target(view(b, [a], evader, vel))
    # A meets the forward path: a point on the slide circle ahead of the evader (y > 0).
    assert np.linalg.norm(target_a) == pytest.approx(8.0, abs=1e-6)
    assert target_a[1] > 1.0
    # B takes the reversed path: behind the evader (y < 0), also on the circle.
    assert np.linalg.norm(target_b) == pytest.approx(8.0, abs=1e-6)
    assert target_b[1] < -1.0
    # Swap who is ahead: the roles swap with them.
    flipped = c.target(view(a, [b], evader, (0.0, -1.6)))
    assert flipped[1] > 1.0  # A is now behind: it covers the way back, which is +y


def test_a_third_pursuer_chases_the_evader():
    c = PincerPursuer()
    c.reset(TaskConfig(num_pursuers=3, num_obstacles=0, evader_speed=1.0))
    evader, vel = (8.0, 0.0), (0.0, 1.0)
    mates = [(4.0, 5.0), (4.0, -5.0)]
    np.testing.assert_allclose(c.target(view((-6.0, 0.0), mates, evader, vel)), evader)


def test_the_pincer_catches_a_faster_evader_that_a_chaser_does_not():
    """At 1.6 m/s (twice the pursuers' speed), 3 obstacles, behind the collision guard, on the same
    four seeded episodes: the pincer catches in most, Angelani's pursuit in fewer."""
    env = make_env(2, 3, 1.6, seed=0, perception=False, guard={"enabled": True})
    caught = {}
    for name in ("pincer", "angelani"):
        outcomes = [run_episode(env, make_controller(name), seed=s).outcome for s in (11, 12, 13, 14)]
        caught[name] = outcomes.count("capture")
    assert caught["pincer"] >= 3
    assert caught["pincer"] > caught["angelani"]


class _FixedTarget(PincerPursuer):
    """The pincer's steering towards a given point, its roles left out."""

    def __init__(self, goal, circulation: float) -> None:
        super().__init__(PincerParams(circulation=circulation))
        self.goal = np.array(goal, float)

    def target(self, view: PursuerView) -> np.ndarray:
        return self.goal


def _command(goal, circulation: float, obstacles) -> np.ndarray:
    c = _FixedTarget(goal, circulation)
    c.reset(TaskConfig(num_pursuers=1, num_obstacles=0, evader_speed=1.0))
    return c.velocity(0, view((0.0, 0.0), [], (5.0, 0.0), (0.0, 0.0), obstacles))


def test_circulation_turns_a_pursuer_round_an_obstacle_in_its_way():
    """An obstacle point 0.9 m ahead, the target 5 m beyond it, slightly to the left (+y): the
    repulsion alone (Khatib's |F| = eta (1/rho - 1/rho0) / rho^2 at clearance rho = 0.58 m, about
    twice the unit force) all but cancels the attraction; circulation turns the part against
    the target by 90 degrees, to the target's side."""
    goal, box = (5.0, 0.3), [(0.9, 0.0)]
    vp = TaskConfig().pursuer_max_speed
    p = PincerParams()
    rho = 0.9 - p.repulsion.body_radius
    f = p.repulsion.eta * (1 / rho - 1 / p.repulsion.rho0) / rho**2
    to = np.array(goal) / np.linalg.norm(goal)
    still = _command(goal, 0.0, box)
    np.testing.assert_allclose(still, vp * to + p.repulsion_gain * vp * f * np.array([-1.0, 0.0]), atol=1e-9)
    assert np.linalg.norm(still) < 0.2 * vp  # the local minimum: next to no speed
    turned = _command(goal, 2.0, box)
    against = f * to[0]  # the repulsion's part against the target direction
    np.testing.assert_allclose(turned, still + 2.0 * vp * against * np.array([0.0, 1.0]), atol=1e-9)
    assert turned[1] > vp  # round the obstacle, on the left (the loop clips it to the speed limit)
    # The target on the right: the turn goes right.
    assert _command((5.0, -0.3), 2.0, box)[1] < -vp


def test_circulation_leaves_a_free_path_alone():
    """No obstacle within the repulsion's reach, or one behind the pursuer: the same command."""
    for box in ([], [(-0.9, 0.0)], [(0.0, 5.0)]):
        np.testing.assert_array_equal(_command((5.0, 0.3), 2.0, box), _command((5.0, 0.3), 0.0, box))
