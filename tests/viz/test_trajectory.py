"""The top-down figure of an episode: the track is the episode's own positions, the same seed
gives the same track, and ``python -m psto_mj.render --out X.png`` writes it."""

from __future__ import annotations

import numpy as np
import pytest

from psto_mj.policies import make_controller
from psto_mj.render import main as render_main
from psto_mj.tasks import make_env
from psto_mj.viz.trajectory import plot_track, record_track


@pytest.fixture(scope="module")
def track():
    env = make_env(2, 3, 0.8, seed=0, episode_steps=120)
    return env, record_track(env, make_controller("janosov"), seed=4)


def test_the_track_is_the_episodes_positions_and_the_same_seed_repeats_it(track):
    env, tr = track
    task = env.task
    assert tr.positions.shape == (task.step_count + 1, 3, 2) and tr.outcome == task.outcome
    # The last row is where the drones are now; the obstacles are this episode's layout.
    np.testing.assert_array_equal(tr.positions[-1], task.state.pos[:, :2])
    np.testing.assert_array_equal(tr.obstacles, np.asarray(task.obstacles).reshape(-1, 2))
    assert len(tr.obstacles) == 3 and tr.arena_radius == task.config.arena.radius
    # Each drone moves at most its speed limit (plus the controller's overshoot) per step.
    step = np.linalg.norm(np.diff(tr.positions, axis=0), axis=-1)
    assert step[:, :2].max() < 1.5 * task.config.pursuer_max_speed * task.config.control_dt
    gaps = np.linalg.norm(tr.positions[:, :2] - tr.positions[:, 2:], axis=-1).min(axis=1)
    np.testing.assert_allclose(tr.closest, gaps)
    if tr.outcome == "capture":
        assert tr.closest[-1] < tr.capture_radius
    again = record_track(env, make_controller("janosov"), seed=4)
    np.testing.assert_array_equal(again.positions, tr.positions)


def test_the_figure_is_written_and_a_bad_suffix_is_refused(track, tmp_path):
    _, tr = track
    out = plot_track(tr, tmp_path / "fig" / "ep.png", title="janosov")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    with pytest.raises(ValueError, match=r"\.png, \.svg, \.pdf; got ep\.gif"):
        plot_track(tr, tmp_path / "ep.gif")


def test_render_writes_a_figure_with_the_evaluations_overrides(tmp_path, capsys):
    out = tmp_path / "ep.svg"
    argv = ["--controller", "apf", "--evader-speed", "2.0", "--override", "evader.brake=true"]
    assert render_main([*argv, "--override", "episode_steps=40", "--out", str(out)]) == 0
    assert out.read_text().lstrip().startswith("<?xml") and "40 steps" in capsys.readouterr().out
    for bad, message in (
        (["--out", str(tmp_path / "ep.gif")], "--out must end in .mp4 or .png"),
        (["--override", "brake", "--out", str(out)], "--override 'brake': expected KEY=VALUE"),
        (["--override", "evader.brake=3", "--out", str(out)], "--override: EvaderConfig.brake must be"),
        (["--rrd", str(tmp_path / "x.rrd"), "--out", str(out)], "--rrd records a video's episode"),
    ):
        with pytest.raises(SystemExit) as err:
            render_main(bad)
        assert err.value.code == 2 and message in capsys.readouterr().err
