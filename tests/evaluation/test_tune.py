"""Tuning heuristics: the random search's draws, its choice, and the file the evaluation reads."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from psto_mj.evaluation.grid import Condition, ControllerSpec
from psto_mj.evaluation.metrics import ConditionMetrics
from psto_mj.evaluation.tune import SPACE, Trial, draw_trials, main, score
from psto_mj.policies import make_controller
from psto_mj.policies.heuristics import PARAMS, flat_params


@pytest.mark.parametrize("name", sorted(SPACE))
def test_trials_start_from_the_defaults_and_stay_within_a_factor_two(name):
    default = flat_params(PARAMS[name]())
    trials = draw_trials(name, 30, np.random.default_rng(4))
    assert trials[0] == default and len(trials) == 30
    for t in trials[1:]:
        for key, x in default.items():
            if key in SPACE[name]:
                assert x / 2 - 1e-4 <= t[key] <= 2 * x + 1e-4
            elif key != "damping_sign":
                assert t[key] == x  # the rest keep their defaults
    moved = np.array([[t[k] for k in SPACE[name]] for t in trials[1:]])
    assert np.all(moved.std(axis=0) > 0)
    assert trials == draw_trials(name, 30, np.random.default_rng(4))  # same seed, same trials


def _metrics(sr: float, ct: float) -> ConditionMetrics:
    captures = round(sr * 10)
    return ConditionMetrics(
        10, captures, sr, 0.0, 1.0, ct if captures else math.nan, 0.0, 0, 0, 10 - captures, 0
    )


def test_score_averages_cells_and_the_best_trial_wins_on_rate_then_time():
    conds = [Condition(0.8, 0, 2), Condition(0.8, 3, 2)]
    specs = [ControllerSpec("a", "apf"), ControllerSpec("b", "apf")]
    metrics = {
        ("a", conds[0]): _metrics(1.0, 100.0),
        ("a", conds[1]): _metrics(0.6, 140.0),
        ("b", conds[0]): _metrics(0.8, 90.0),
        ("b", conds[1]): _metrics(0.0, 0.0),
    }
    (sr_a, ct_a), (sr_b, ct_b) = score(specs, conds, metrics)
    assert (sr_a, ct_a) == (pytest.approx(0.8), pytest.approx(120.0))
    assert (sr_b, ct_b) == (pytest.approx(0.4), pytest.approx(90.0))  # cells without captures drop out
    trials = [
        Trial("apf", 0, {}, 0.8, 120.0),
        Trial("apf", 1, {}, 0.8, 110.0),
        Trial("apf", 2, {}, 0.9, 200.0),
    ]
    assert [t.index for t in sorted(trials, key=Trial.key)] == [2, 1, 0]


def test_a_small_tuning_run_writes_a_file_the_evaluation_reads(tmp_path, capsys):
    out = tmp_path / "tuned.json"
    argv = [
        "apf",
        "--trials",
        "2",
        "--episodes",
        "2",
        "--obstacles",
        "0",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    data = json.loads(out.read_text())
    assert data["seed"] == 1 and data["speed"] == 0.8  # the selection seed, not the evaluation's 0
    best = data["controllers"]["apf"]
    rows = out.with_suffix(".csv").read_text().splitlines()
    assert rows[0].startswith("controller,trial,success_rate,capture_time") and len(rows) == 3
    rates = {int(r.split(",")[1]): float(r.split(",")[2]) for r in rows[1:]}
    assert best["selection_success_rate"] == pytest.approx(max(rates.values()))
    c = make_controller(f"apf@{out}")
    assert flat_params(c.params) == best["params"]
    assert "apf: trial" in capsys.readouterr().out


def test_bad_flags_are_usage_errors(tmp_path):
    for argv in (["hover", "--out", "x.json"], ["apf", "--trials", "0", "--out", "x.json"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2


def test_overrides_set_the_trials_worlds_and_are_recorded(tmp_path):
    out = tmp_path / "short.json"
    argv = ["pincer", "--trials", "2", "--episodes", "2", "--obstacles", "0", "--workers", "1"]
    # Half a second per episode: no team starting metres away can catch the evader in it.
    overrides = ["--override", "episode_steps=5", "--override", "perception=false"]
    assert main([*argv, *overrides, "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["overrides"] == {"episode_steps": 5, "perception": False}
    rows = out.with_suffix(".csv").read_text().splitlines()[1:]
    assert len(rows) == 2 and all(float(r.split(",")[2]) == 0.0 for r in rows)
    for bad in (["--override", "no_such_field=1"], ["--override", "perception"]):
        with pytest.raises(SystemExit) as e:
            main(["pincer", *bad, "--out", str(out)])
        assert e.value.code == 2
