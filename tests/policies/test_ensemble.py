"""``A&B``: PSTO policies averaged before the speed limit, flown as the members fly, refused where
the members could not share one observation or one way of flying."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.ensemble import Averaged
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env


def test_the_command_is_the_members_mean_flown_at_the_speed_limit(psto_observation):
    both = make_controller("psto+plain&psto")
    plain, sym = both.members
    env = make_env(3, 3, 2.0, seed=0)
    both.reset(env.task.config)
    obs = psto_observation(1)
    mean = 0.5 * (plain.act_arrays(obs["psto"], obs["proprio"]) + sym.act_arrays(obs["psto"], obs["proprio"]))
    np.testing.assert_allclose(both.act_arrays(obs["psto"], obs["proprio"]), mean, atol=1e-7)
    limit = env.task.config.pursuer_max_speed
    here = both.act(obs)
    np.testing.assert_allclose(here, plain.flown(mean, limit), atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(here, axis=1), limit, rtol=1e-6)
    # Two different members: the mean is neither of them.
    assert np.abs(here - plain.act(obs)).max() > 1e-4 and np.abs(here - sym.act(obs)).max() > 1e-4


def test_a_policy_averaged_with_itself_flies_its_episode():
    env = make_env(2, 3, 1.2, seed=0, episode_steps=80)
    alone = run_episode(env, make_controller("psto"), seed=5)
    twice = run_episode(env, make_controller("psto&psto"), seed=5)
    assert (twice.outcome, twice.steps) == (alone.outcome, alone.steps)
    assert twice.episode_return == pytest.approx(alone.episode_return, abs=1e-9)


def test_it_keeps_the_members_task_and_names_them():
    both = make_controller("psto+plain & psto")
    assert both.name == "psto+plain&psto" and [m.symmetric for m in both.members] == [False, True]
    assert both.task_overrides == make_controller("psto").task_overrides


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("psto&janosov", "averages PSTO policies"),
        ("psto&teacher", "averages PSTO policies"),
        ("psto+mean&psto", "differ in their speed"),
        ("psto&&psto", "no empty part"),
        ("psto&", "no empty part"),
    ],
)
def test_members_that_cannot_be_averaged_are_refused(name, message):
    with pytest.raises(ValueError, match=message):
        make_controller(name)


def test_one_member_is_not_an_ensemble():
    with pytest.raises(ValueError, match="two or more"):
        Averaged([make_controller("psto")])
