"""The multi-modal APF evader: each mode's behaviour, and the full-episode properties."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env
from psto_mj.tasks.config import EvaderConfig
from psto_mj.tasks.evader import APFEvader


def evader(speed=1.6):
    e = APFEvader(EvaderConfig(), speed, 9.0, 0.2, 1.4, 0.8, 0.1)
    e.reset(np.random.default_rng(0), heading=np.array([1.0, 0.0]))
    return e


def test_flees_directly_away_from_one_pursuer_in_open_space():
    e = evader()
    cmd = e(np.array([0.0, 0.0]), np.zeros(2), np.array([[-3.0, 0.0]]), np.zeros((0, 2)))
    assert e.mode == "flee"
    np.testing.assert_allclose(cmd, [1.6, 0.0], atol=1e-9)


def test_slides_along_the_wall_when_cornered():
    e = evader()
    # At the wall (x = 8.5, clearance 0.18 m), a pursuer straight behind pushes it outwards.
    cmd = e(np.array([8.5, 0.0]), np.array([0.0, 1.0]), np.array([[6.5, 0.0]]), np.zeros((0, 2)))
    assert e.mode == "slide"
    assert abs(cmd[1]) > 1.2 and cmd[0] < 0.5  # mostly tangential, never into the wall
    assert np.linalg.norm(cmd) == pytest.approx(1.6)
    # It keeps its side while the pursuer is not close (hysteresis).
    again = e(np.array([8.5, 0.3]), cmd, np.array([[6.5, 0.0]]), np.zeros((0, 2)))
    assert np.sign(again[1]) == np.sign(cmd[1])


def test_slides_around_an_obstacle():
    e = evader()
    cmd = e(np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([[-2.5, 0.1]]), np.array([[0.7, 0.0]]))
    assert e.mode == "slide"
    assert abs(cmd[1]) > abs(cmd[0])


def test_slips_between_two_pursuers_with_a_wide_gap():
    e = evader(2.0)
    cmd = e(np.array([0.0, 0.0]), np.zeros(2), np.array([[1.5, 3.0], [1.5, -3.0]]), np.zeros((0, 2)))
    assert e.mode == "slip"
    np.testing.assert_allclose(cmd, [2.0, 0.0], atol=1e-9)
    # With a narrow gap the pursuers would close in first: no slip.
    e(np.array([0.0, 0.0]), np.zeros(2), np.array([[1.5, 1.5], [1.5, -1.5]]), np.zeros((0, 2)))
    assert e.mode != "slip"


def test_wanders_when_everyone_is_far_and_holds_each_heading():
    e = evader(1.0)
    headings = []
    for _ in range(40):
        cmd = e(np.array([0.0, 0.0]), np.zeros(2), np.array([[-8.0, 0.0]]), np.zeros((0, 2)))
        assert e.mode == "wander"
        headings.append(np.arctan2(cmd[1], cmd[0]))
    changes = np.count_nonzero(np.abs(np.diff(headings)) > 1e-9)
    assert 2 <= changes <= 5  # a new heading every 1.0-1.4 s over 4 s


@pytest.mark.parametrize("seed", range(4))
def test_fast_evader_is_not_caught_by_a_pursuer_that_stands_still(seed):
    env = make_env(1, 3, 1.6, seed=seed, perception=False)
    result = run_episode(env, make_controller("hover"))
    assert result.outcome in ("timeout", "escape") and result.outcome != "capture"


def test_evader_keeps_moving_and_does_not_get_stuck_in_corners():
    """APF fields have local minima (a corner where repulsion cancels the escape direction); the
    tangential and wander modes must keep the evader moving. Being pinned or herded by
    pursuers is the pursuers' success, not a local minimum, so this counts the windows where
    no pursuer comes within 4.5 m (the evader wanders there); the pressed case is the corner
    scenario below."""
    env = make_env(2, 9, 1.6, seed=11)
    ctl = make_controller("janosov")
    window = 30  # 3 s
    checked = 0
    for seed in range(6):
        rows: list[np.ndarray] = []
        run_episode(
            env,
            ctl,
            seed=seed,
            callback=lambda e, ts, a, rows=rows: rows.append(e.task.state.pos[:, :2].copy()),
        )
        pos = np.array(rows)
        track = pos[:, -1]
        d_min = np.linalg.norm(pos[:, :-1] - track[:, None], axis=-1).min(axis=1)
        speed = np.linalg.norm(np.diff(track, axis=0), axis=1) / 0.1
        assert np.mean(speed < 0.3) < 0.05, (
            f"seed {seed}: evader nearly still {np.mean(speed < 0.3):.0%} of the time"
        )
        for k in range(len(track) - window):
            if d_min[k : k + window].min() > 4.5:
                checked += 1
                # How far the path spreads (a U-turn returns to its start but spreads widely).
                seg = track[k : k + window + 1]
                spread = np.linalg.norm(seg - seg.mean(axis=0), axis=1).max()
                assert spread > 0.5, f"seed {seed}, step {k}: stuck within {spread:.2f} m for 3 s, unpressed"
    assert checked > 50  # the check did look at a good part of the episodes


def test_evader_escapes_a_wall_obstacle_corner():
    env = make_env(2, 1, 1.6, seed=0, perception=False)
    env.reset()
    task = env.task
    # A corner: an obstacle 0.8 m from the wall at +x, the evader between them, pursuers closing in.
    corner = np.array([[7.8, 0.0]])
    task.arena.place_obstacles(env.physics, corner)
    task.obstacles = corner
    q = env.physics.data.qpos
    for i, xy in enumerate(([4.5, -1.5], [4.5, 1.5], [8.55, 0.6])):
        a = task._layout["qpos"][i]
        q[a : a + 2] = xy
    ctl = make_controller("janosov")
    ctl.reset(task.config)
    obs = env.step(np.zeros((2, 2))).observation
    start = task.state.pos[-1, :2].copy()
    for _ in range(40):
        ts = env.step(ctl.act(obs))
        obs = ts.observation
        if ts.last():
            break
    assert np.linalg.norm(task.state.pos[-1, :2] - start) > 2.0 or task.outcome == "escape"


def test_at_two_metres_a_second_the_braking_evader_stays_in_the_arena():
    """Without the brake, the evader's wall repulsion stops it too late at 2.0 m/s and it leaves
    the arena in most of these episodes; with the guard on its commands, in none."""
    escapes = {}
    for brake in (False, True):
        env = make_env(2, 0, 2.0, seed=0, perception=False, evader={"brake": brake})
        outcomes = [run_episode(env, make_controller("janosov"), seed=s).outcome for s in range(6)]
        escapes[brake] = outcomes.count("escape")
    assert escapes[False] >= 3
    assert escapes[True] == 0
