"""The warm start's demonstrations: a heuristic's own, and DAgger's (one flies, another labels)."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.policies.rollout import run_episode
from psto_mj.tasks import make_env
from psto_mj.training.curriculum import Stage
from psto_mj.training.warm_start import collect, merge

STAGE = Stage(team_size=2, speed=(1.0, 1.0), obstacles=(3, 3), capture_radius=1.4)
TASK = {"perception": False, "episode_steps": 30}


def test_dagger_labels_the_states_the_other_controller_flies_into():
    """Hover flies, the pincer labels: the episodes are hover's (the team never moves towards
    the evader, so nothing is caught), every label is what the pincer does in that state."""
    own = collect("hover", [STAGE], 2, TASK, 0, 5, 0.99, progress=False)
    labelled = collect("hover", [STAGE], 2, TASK, 0, 5, 0.99, progress=False, labeler="pincer")
    assert len(own) == len(labelled) == 2 * 2 * 30
    np.testing.assert_array_equal(own.action, 0.0)
    np.testing.assert_array_equal(labelled.critic, own.critic)  # the same states: hover's
    np.testing.assert_array_equal(labelled.returns, own.returns)  # and the returns of hover's flight
    assert labelled.outcomes == own.outcomes == ["timeout", "timeout"]
    # The first label is the pincer's command in the first state of the first episode, rebuilt
    # as the collection builds it (world seed, stage draw and episode seed from the episode's seed).
    seed = 5 * 100_003
    env = make_env(num_pursuers=2, seed=seed, **TASK)
    env.task.configure_episodes(**STAGE.sample(np.random.default_rng(seed)))
    states: list = []
    run_episode(
        env, make_controller("hover"), seed=seed, callback=lambda e, ts, a: states.append(ts.observation)
    )
    pincer = make_controller("pincer")
    pincer.reset(env.task.config)
    np.testing.assert_allclose(labelled.action[:2], pincer.act(states[0]), atol=1e-6)
    assert np.abs(labelled.action).max() > 0.5  # it chases; hover does not


def test_each_stage_can_have_its_own_labeller():
    """Per-stage specs: episodes cycle through the stages, and each is labelled by its stage's
    demonstrator (hover labels zeros, the pincer chases); a list of the wrong length is refused."""
    other = Stage(team_size=2, speed=(1.2, 1.2), obstacles=(0, 0), capture_radius=1.4)
    stages = [STAGE, other]
    mixed = collect("hover", stages, 2, TASK, 0, 5, 0.99, progress=False, labeler=["hover", "pincer"])
    pincer = collect("hover", stages, 2, TASK, 0, 5, 0.99, progress=False, labeler="pincer")
    rows = 2 * 30  # an episode's: two pursuers, 30 steps, hover never catches
    np.testing.assert_array_equal(mixed.action[:rows], 0.0)
    assert np.abs(pincer.action[:rows]).max() > 0.5
    np.testing.assert_array_equal(mixed.action[rows:], pincer.action[rows:])
    np.testing.assert_array_equal(mixed.critic, pincer.critic)  # the same flights
    with pytest.raises(ValueError, match="1 demonstrator specs for 2 stages"):
        collect("hover", stages, 2, TASK, 0, 5, 0.99, progress=False, labeler=["pincer"])


def test_merged_demonstrations_keep_every_row_in_order():
    a = collect("hover", [STAGE], 1, TASK, 0, 1, 0.99, progress=False)
    b = collect("pincer", [STAGE], 1, TASK, 0, 2, 0.99, progress=False)
    both = merge([a, b])
    assert len(both) == len(a) + len(b)
    np.testing.assert_array_equal(both.action[: len(a)], a.action)
    np.testing.assert_array_equal(both.action[len(a) :], b.action)
    assert both.outcomes == a.outcomes + b.outcomes


WIDTHS = {"psto": (2, 6, 120), "proprio": (12,), "critic": (59,), "intent": (92,)}
"""Per-row shapes the default task makes (the loader checks a file against them)."""


def test_saved_rows_load_back_exactly_and_other_files_are_refused(tmp_path):
    import pytest

    from psto_mj.training.warm_start import load_rows, save_rows

    demos = collect("pincer", [STAGE], 2, TASK, 0, 3, 0.99, progress=False)
    path = tmp_path / "demonstrations.npz"
    save_rows(demos, path)
    back = load_rows(path, WIDTHS)
    for key in ("psto", "proprio", "critic", "intent", "action", "returns"):
        np.testing.assert_array_equal(getattr(back, key), getattr(demos, key))
        assert getattr(back, key).dtype == getattr(demos, key).dtype
    assert back.outcomes == demos.outcomes and len(back) == len(demos) == 2 * 2 * 30
    assert not list(tmp_path.glob("*.tmp*"))  # written atomically
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_rows(tmp_path / "none.npz", WIDTHS)
    np.savez(tmp_path / "partial.npz", action=demos.action)
    with pytest.raises(ValueError, match="lacks psto, proprio"):
        load_rows(tmp_path / "partial.npz", WIDTHS)
    with pytest.raises(ValueError, match=r"psto rows have shape \(2, 6, 120\).*makes \(2, 6, 60\)"):
        load_rows(path, {**WIDTHS, "psto": (2, 6, 60)})
    (tmp_path / "text.npz").write_text("not an archive")
    with pytest.raises(ValueError, match="not a demonstrations.npz"):
        load_rows(tmp_path / "text.npz", WIDTHS)


def test_kept_rows_are_checked_against_the_warm_starts_worlds_not_the_training_task(tmp_path):
    """The demonstrations are made in ``bc_task``'s worlds (the teacher trains without LiDAR but
    clones in worlds with it), so a file's rows must match that task's PSTO."""
    import pytest

    from psto_mj.training.config import make_config
    from psto_mj.training.runner import read_rows
    from psto_mj.training.warm_start import save_rows

    path = tmp_path / "demonstrations.npz"
    save_rows(collect("pincer", [STAGE], 1, TASK, 0, 3, 0.99, progress=False), path)
    narrow = {"psto": {"cols": 60}}
    fits = make_config("default", bc_rows=str(path), task=narrow, bc_task={})
    assert len(read_rows(fits)) == 2 * 30
    with pytest.raises(ValueError, match=r"psto rows have shape \(2, 6, 120\).*makes \(2, 6, 60\)"):
        read_rows(make_config("default", bc_rows=str(path), bc_task=narrow))
