"""The lookahead pincer: its model against the simulator, its rollouts by hand, and its plans."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.base import PursuerView, obstacle_centres
from psto_mj.policies.lookahead import MISS, PURSUER_LAG, LookaheadParams, LookaheadPincer, _plan, _rollout
from psto_mj.policies.pincer import PincerPursuer
from psto_mj.tasks import make_env
from psto_mj.tasks.config import TaskConfig

NO_GUARD = np.array([0.0, 0.0, 0.15, 1.0])


def model(n: int = 2, obstacles: int = 0, speed: float = 1.6, **params) -> LookaheadPincer:
    c = LookaheadPincer(LookaheadParams(**params))
    c.reset(TaskConfig(num_pursuers=n, num_obstacles=obstacles, evader_speed=speed))
    return c


def compass(c, n: int) -> np.ndarray:
    """Every pursuer's headings (N, H, 2): the world-fixed compass."""
    return np.broadcast_to(c._compass, (n, *c._compass.shape)).copy()


def rollout(c, p, e, centres=(), plan=None, guard=NO_GUARD, bound=1e9, vel=None, ev_vel=(0, 0)):
    p = np.array(p, float)
    plan = np.zeros((len(p), 3)) if plan is None else np.array(plan, float)
    vel = np.zeros_like(p) if vel is None else np.array(vel, float)
    state = np.array([1.0, 0.0, 1.0, 0.0, 0.5, 0.0, 2.0])
    args = (np.array(e, float), np.array(ev_vel, float), state, np.array(centres, float).reshape(-1, 2))
    return _rollout(p, vel, *args, plan, c._prm, c._wprm, c._ev_prm, np.asarray(guard, float), bound)


def test_the_modelled_velocity_lag_is_the_one_fitted_in_flight():
    """Pursuers flying the pincer in the simulator: the least-squares lag of their velocity behind
    its (guarded) command, one policy step to the next, is PURSUER_LAG within 0.03, and it
    predicts the next velocity to 0.05 m/s rms (the command itself as the prediction: 0.2 m/s).
    From a hover the response is slower at first (the drone tilts before it accelerates): the
    model is for commands that change in flight, as the rollouts' do."""
    env = make_env(2, 6, 1.6, seed=3, perception=False, guard={"enabled": True})
    ctl = PincerPursuer()
    ts = env.reset()
    ctl.reset(env.task.config)
    v0, cmd, v1 = [], [], []
    for _ in range(120):
        if ts.last():
            break
        before = env.task.state.vel[:2, :2].copy()
        ts = env.step(ctl.act(ts.observation))
        v0.append(before)
        cmd.append(env.task._controller.v_ref[:2, :2].copy())
        v1.append(env.task.state.vel[:2, :2].copy())
    v0, cmd, v1 = (np.array(x).ravel() for x in (v0, cmd, v1))
    lag = float((v1 - v0) @ (cmd - v0) / ((cmd - v0) @ (cmd - v0)))
    assert lag == pytest.approx(PURSUER_LAG, abs=0.03)
    assert np.sqrt(np.mean((v0 + PURSUER_LAG * (cmd - v0) - v1) ** 2)) < 0.05
    assert np.sqrt(np.mean((cmd - v1) ** 2)) > 0.1


def test_a_pursuer_within_the_capture_radius_has_caught_at_once():
    c = model()
    assert rollout(c, [(0.0, 0.0), (-4.0, 0.0)], (1.0, 0.0)) == 0.0


def test_a_held_heading_into_a_box_is_a_miss_unless_the_guard_cuts_it():
    """Pursuer 0, flying +x at its speed limit, holds that heading for 2 s towards a box 1.2 m
    ahead (the evader far off): without the guard it flies into the box; behind the guard (margin
    0.15 m) it stops short of it."""
    c = model(obstacles=1, hold=2.0)
    plan = [(1.0, 0.0, c._wprm[8]), (0.0, 0.0, 0.0)]
    p, e, box, vel = [(0.0, 0.0), (-3.0, -3.0)], (-6.0, 5.0), [(1.2, 0.0)], [(0.8, 0.0), (0.0, 0.0)]
    assert rollout(c, p, e, box, plan, vel=vel) == MISS
    assert rollout(c, p, e, box, plan, vel=vel, guard=[1.0, 0.0, 0.15, 1.0]) < MISS


def test_two_pursuers_flown_into_each_other_are_a_miss():
    """Two pursuers 1.2 m apart hold headings towards each other for 2 s (the evader far off)."""
    c = model(hold=2.0)
    p, e = [(-0.6, 0.0), (0.6, 0.0)], (-6.0, 5.0)
    vel = [(0.8, 0.0), (-0.8, 0.0)]
    k = c._wprm[8]  # the hold, in model steps
    assert rollout(c, p, e, plan=[(1.0, 0.0, k), (-1.0, 0.0, k)], vel=vel) == MISS
    assert rollout(c, p, e, plan=[(0.0, 1.0, k), (0.0, -1.0, k)]) < MISS  # apart: no contact


def test_a_rollout_still_running_at_its_bound_returns_the_bound():
    c = model()
    p, e = [(-6.0, 0.0), (-6.0, 1.0)], (6.0, 0.0)
    assert rollout(c, p, e) > 1.0
    assert rollout(c, p, e, bound=1.0) == 1.0


def test_the_chosen_plan_is_never_predicted_worse_than_the_pincer():
    """On random 3-vs-1 scenes the plan's rollout captures no later than the pincer's own."""
    rng = np.random.default_rng(4)
    c = model(n=3, obstacles=4, speed=1.4, horizon=8.0)
    guard = np.array([1.0, 1.0, 0.15, 1.0])
    chosen = 0
    for _ in range(12):
        p = rng.uniform(-5.0, 5.0, (3, 2))
        e = rng.uniform(-5.0, 5.0, 2)
        boxes = rng.uniform(-6.0, 6.0, (4, 2))
        state = np.array([1.0, 0.0, 1.0, 0.0, 0.5, 0.0, 2.0])
        args = (p, np.zeros((3, 2)), e, np.zeros(2), state, boxes)
        plan, weights = _plan(*args, compass(c, 3), c.params.margin, 0.0, c._prm, c._wprm, c._ev_prm, guard)
        np.testing.assert_array_equal(weights.sum(axis=1), 1.0)  # one-hot: the choice
        base = _rollout(*args, np.zeros((3, 3)), c._prm, c._wprm, c._ev_prm, guard, 1e9)
        cost = _rollout(*args, plan, c._prm, c._wprm, c._ev_prm, guard, 1e9)
        assert cost <= base
        if plan[:, 2].any():
            chosen += 1
            assert cost < base - c.params.margin + 1e-9
    assert chosen > 0  # the scenes do exercise a heading other than the pincer's


def test_with_a_temperature_the_weights_are_the_softmin_of_the_costs():
    """The same scene planned at temperature 0 and 0.5 s: the blend puts its largest weight where
    the plain plan chose, every weight is positive and they sum to 1; each heading's weight
    relative to the best is exp(-(cost - best) / T), its cost recomputed on its own."""
    rng = np.random.default_rng(9)
    c = model(n=2, obstacles=3, speed=1.6, horizon=8.0)
    guard = np.array([1.0, 1.0, 0.15, 1.0])
    p, e, boxes = rng.uniform(-5.0, 5.0, (2, 2)), rng.uniform(-5.0, 5.0, 2), rng.uniform(-6.0, 6.0, (3, 2))
    state = np.array([1.0, 0.0, 1.0, 0.0, 0.5, 0.0, 2.0])
    args = (p, np.zeros((2, 2)), e, np.zeros(2), state, boxes, compass(c, 2), c.params.margin)
    rest = (c._prm, c._wprm, c._ev_prm, guard)
    plan, hard = _plan(*args, 0.0, *rest)
    _, soft = _plan(*args, 0.5, *rest)
    np.testing.assert_allclose(soft.sum(axis=1), 1.0)
    assert (soft > 0).all()
    np.testing.assert_array_equal(soft.argmax(axis=1), hard.argmax(axis=1))
    # Pursuer 0's weights from its candidates' costs (pursuer 1 on the pincer in every rollout).
    costs = []
    for h in range(-1, len(c._compass)):
        trial = np.zeros((2, 3))
        if h >= 0:
            trial[0] = (*c._compass[h], c._wprm[8])
        costs.append(_rollout(*args[:6], trial, *rest, 1e9) - (c.params.margin if h < 0 else 0.0))
    costs = np.array(costs)
    near = costs - costs.min() < 2.0  # rollouts beyond 4 T stop early, so compare the close ones
    assert near.sum() >= 2
    w = np.exp(-(costs - costs.min()) / 0.5)
    np.testing.assert_allclose(soft[0, near] / soft[0].max(), w[near], rtol=1e-9)


def test_with_a_margin_no_rollout_can_beat_it_flies_the_pincer():
    env = make_env(2, 3, 1.2, seed=5, perception=False)
    ts = env.reset()
    look = LookaheadPincer(LookaheadParams(margin=1e6, horizon=4.0))
    pincer = PincerPursuer()
    look.reset(env.task.config)
    pincer.reset(env.task.config)
    for _ in range(30):
        a = look.act(ts.observation)
        np.testing.assert_allclose(a, pincer.act(ts.observation), atol=1e-12)
        np.testing.assert_array_equal(look.choice, -1)  # the pincer's own command, every pursuer
        ts = env.step(a)


def test_parameters_nest_two_levels_deep_and_keep_integers():
    c = make_controller('lookahead@{"headings": 6, "pincer.repulsion.rho0": 1.5, "pincer.reach": 0.5}')
    assert c.params.headings == 6 and isinstance(c.params.headings, int)
    assert c.params.pincer.repulsion.rho0 == 1.5 and c.params.pincer.reach == 0.5
    assert len(c._compass) == 6
    with pytest.raises(ValueError, match="no parameter 'pincer.nope'"):
        make_controller('lookahead@{"pincer.nope": 1}')


def _scene_views(turn: float) -> list[PursuerView]:
    """A 2-vs-1 scene with no obstacles, turned by ``turn`` rad about the arena's centre."""
    r = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    pos = np.array([[-3.0, 1.0], [2.5, -2.0]]) @ r.T
    vel = np.array([[0.4, 0.1], [-0.2, 0.5]]) @ r.T
    ev_pos, ev_vel = np.array([1.5, 3.0]) @ r.T, np.array([1.1, -0.6]) @ r.T
    return [
        PursuerView(pos[i], vel[i], 0.0, pos[1 - i][None], vel[1 - i][None], ev_pos, ev_vel, np.zeros((0, 2)))
        for i in range(2)
    ]


def _plan_views(c, views: list[PursuerView], headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, vel = np.array([v.pos for v in views]), np.array([v.vel for v in views])
    ev_pos, ev_vel = views[0].evader_pos, views[0].evader_vel
    state = np.array([*ev_vel / np.linalg.norm(ev_vel)] * 2 + [0.5, 0.0, 2.0])
    rest = (c.params.margin, 0.0, c._prm, c._wprm, c._ev_prm, NO_GUARD)
    return _plan(p, vel, ev_pos, ev_vel, state, np.zeros((0, 2)), headings, *rest)


def test_relative_headings_start_along_the_pincer_and_turn_with_the_world():
    """relative=1: each pursuer's first heading is its pincer command's direction, the others
    evenly round from it; the same scene turned by 0.7 rad gives headings turned by 0.7 rad and,
    with no obstacles to break the symmetry, the same plan weights. The compass's choice does
    not turn with the scene."""
    c = model(speed=1.4, relative=1, horizon=8.0)
    turn = 0.7
    r = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    turned, fixed = [], []
    for angle in (0.0, turn):
        views = _scene_views(angle)
        h = c._turned(views)
        for i, view in enumerate(views):
            own = c._pincer.velocity(i, view)
            np.testing.assert_allclose(h[i, 0], own / np.linalg.norm(own), atol=1e-12)
            np.testing.assert_allclose(h[i] @ h[i, 0], np.cos(2 * np.pi * np.arange(8) / 8), atol=1e-12)
        turned.append((h, *_plan_views(c, views, h)))
        fixed.append(_plan_views(c, views, compass(c, 2))[0])
    (h0, plan0, w0), (h1, plan1, w1) = turned
    assert plan0[:, 2].any()  # a heading other than the pincer's is chosen
    np.testing.assert_allclose(h1, h0 @ r.T, atol=1e-9)
    np.testing.assert_array_equal(w1, w0)
    np.testing.assert_allclose(plan1[:, :2], plan0[:, :2] @ r.T, atol=1e-9)
    assert not np.allclose(fixed[1][:, :2], fixed[0][:, :2] @ r.T, atol=1e-3)
    with pytest.raises(ValueError, match="relative"):
        LookaheadParams(relative=2)


def test_it_reads_the_true_boxes_from_the_global_state():
    env = make_env(2, 6, 1.0, seed=3, perception=False)
    ts = env.reset()
    centres = obstacle_centres(ts.observation["global_state"], env.task.config.arena.radius)
    np.testing.assert_allclose(
        np.sort(centres, axis=0), np.sort(env.task.obstacles.reshape(-1, 2), axis=0), atol=1e-4
    )


def test_the_lookahead_catches_a_fast_evader_the_pincer_does_not():
    """4-vs-1 at 2.0 m/s (2.5 times the pursuers' speed), 3 obstacles, both behind the guard
    against the braking evader, on the same four seeded episodes: the pincer catches the evader
    in two (the others time out), the lookahead in all four."""
    from psto_mj.policies.rollout import run_episode

    env = make_env(4, 3, 2.0, seed=0, perception=False, guard={"enabled": True}, **{"evader.brake": True})
    caught = {}
    for name in ("pincer", "lookahead"):
        outcomes = [run_episode(env, make_controller(name), seed=s).outcome for s in (21, 22, 23, 24)]
        caught[name] = outcomes.count("capture")
    assert caught["lookahead"] == 4
    assert caught["pincer"] < caught["lookahead"]
