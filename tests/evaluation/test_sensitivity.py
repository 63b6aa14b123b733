"""Branching an episode: the replay is exact, a turn turns, and the summary counts right."""

from __future__ import annotations

import math

import numpy as np
import pytest

from psto_mj.evaluation.grid import Condition, episode_seed
from psto_mj.evaluation.sensitivity import Point, Turned, main, measure, summarize, table
from psto_mj.policies import make_controller
from psto_mj.policies.base import Controller
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_config, make_env

SHORT = {"episode_steps": 60}
COND = Condition(1.0, 0, 2)


class Constant(Controller):
    """The same two commands every step; counts the observations it saw."""

    def reset(self, config) -> None:
        super().reset(config)
        self.seen = 0

    def act(self, obs):
        self.seen += 1
        return np.array([[1.0, 0.0], [0.0, 0.5]])


def test_a_turn_rotates_the_commands_for_its_hold_after_the_prefix():
    prefix = [np.full((2, 2), 9.0)] * 2
    turned = Turned(Constant(), prefix, angles=np.array([math.pi / 2, 0.0]), hold=3)
    turned.reset(make_config(2, 0, 1.0))
    out = [turned.act({}) for _ in range(7)]
    np.testing.assert_array_equal(out[0], prefix[0])
    np.testing.assert_allclose(out[2], [[0.0, 1.0], [0.0, 0.5]], atol=1e-12)
    np.testing.assert_allclose(out[4], [[0.0, 1.0], [0.0, 0.5]], atol=1e-12)
    np.testing.assert_array_equal(out[5], [[1.0, 0.0], [0.0, 0.5]])  # the hold is over
    assert turned.inner.seen == 7  # it saw the prefix's observations too
    assert len(turned.commands) == 7


def test_replaying_the_recorded_commands_flies_the_same_episode():
    env = make_env(config=make_config(2, 3, 1.0, **SHORT), seed=0)
    controller = make_controller("janosov")
    seed = episode_seed(COND, 0, 0)
    own = Turned(controller)
    first = run_episode(env, own, seed=seed)
    again = Turned(controller, own.commands[:30], angles=np.zeros(2), hold=10)
    second = run_episode(env, again, seed=seed)
    assert (second.outcome, second.steps) == (first.outcome, first.steps)
    np.testing.assert_allclose(np.stack(again.commands), np.stack(own.commands), atol=1e-12)
    # A real turn after the same prefix changes what is flown from step 30 on, not before.
    turned = Turned(controller, own.commands[:30], angles=np.array([1.0, -1.0]), hold=10)
    run_episode(env, turned, seed=seed)
    np.testing.assert_array_equal(np.stack(turned.commands[:30]), np.stack(own.commands[:30]))
    assert not np.allclose(turned.commands[30], own.commands[30])


def test_summary_counts_changes_flips_and_the_gain_correlation():
    pts = [
        Point(0, 5, 100, 100, 80, 82, (True, True, True, True)),
        Point(0, 9, 100, 110, 60, 60, (True, True, True, True)),
        Point(1, 3, 60, 60, 60, 50, (False, False, False, True)),
    ]
    s = summarize(pts)
    assert s["tiny"]["changed"] == pytest.approx(1 / 3)
    assert s["tiny"]["mean_abs"] == pytest.approx(10 / 3)
    assert s["deviation"]["mean_abs"] == pytest.approx((20 + 40 + 0) / 3)
    assert s["deviation vs deviation + tiny"]["flips"] == pytest.approx(1 / 3)
    assert s["deviation"]["flips"] == 0.0
    gain, gain_tiny = np.array([20, 40, 0.0]), np.array([18, 50, 10.0])
    assert s["gain"]["correlation"] == pytest.approx(np.corrcoef(gain, gain_tiny)[0, 1])
    assert s["gain"]["mean"] == pytest.approx(20.0)
    assert "| tiny | 33 % | 3.3 | 0 % |" in table(s, 3)
    with pytest.raises(ValueError, match="no branch points"):
        summarize([])


def test_measure_is_seeded_and_scores_are_capture_times_or_the_limit():
    a = measure("janosov", COND, episodes=1, seed=4, points=2, hold=5, overrides=SHORT)
    b = measure("janosov", COND, episodes=1, seed=4, points=2, hold=5, overrides=SHORT)
    assert a == b and len(a) == 2
    for p in a:
        for score, caught in zip((p.base, p.tiny, p.deviation, p.deviation_tiny), p.captured, strict=True):
            assert 1 <= score <= 60 and (caught or score == 60)
        assert 0 <= p.t0 < 60


def test_the_command_line_refuses_bad_flags(capsys):
    with pytest.raises(SystemExit):
        main(["--hold", "0"])
    assert "must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--episodes", "1", "--override", "episode_steps=-3"])
    assert "episode_steps" in capsys.readouterr().err
