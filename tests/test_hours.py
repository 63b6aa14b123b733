"""python -m psto_mj.hours: lineage clocks, checkpoint order, the cache, the plot."""

from __future__ import annotations

import csv
import warnings

import pytest
import torch

from psto_mj import hours
from psto_mj.policies.learned import LearnedPolicy


def checkpoint(path, wall_time: float | None, iteration: int):
    """A policy file with a training clock (slim policies have none)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        LearnedPolicy.untrained(iteration).save(path)
    data = torch.load(path, weights_only=False)
    data["iteration"] = iteration
    if wall_time is not None:
        data["wall_time"] = wall_time
    torch.save(data, path)
    return path


def test_run_directories_list_their_checkpoints_by_iteration_and_clocks_add_up(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for it in (100, 25, 5):
        checkpoint(run / f"model_{it}.pt", 36.0 * it, it)
    assert [p.name for p in hours.run_checkpoints(run)] == ["model_5.pt", "model_25.pt", "model_100.pt"]
    assert hours.wall_hours(run / "model_100.pt")[:2] == (1.0, 100)
    assert hours.wall_hours(f"{run / 'model_25.pt'}+full")[:2] == (0.25, 25)  # flown at full speed
    with pytest.raises(Exception, match="no wall_time"):
        hours.wall_hours(checkpoint(tmp_path / "slim.pt", None, 1))
    with pytest.raises(ValueError, match="NAME=PATH"):
        hours.parse_lineages(["student"], "--lineage")
    assert hours.parse_lineages(["s=a+b"], "--after") == {"s": ["a", "b"]}


def test_each_checkpoint_is_evaluated_once_and_placed_after_its_parents(tmp_path, monkeypatch):
    teacher = checkpoint(tmp_path / "teacher.pt", 1800.0, 10)
    run = tmp_path / "student"
    run.mkdir()
    checkpoint(run / "model_1.pt", 360.0, 1)
    checkpoint(run / "model_2.pt", 720.0, 2)
    calls = []

    def fake(path, speeds, obstacles, episodes, seed, workers):
        calls.append(path.name)
        sr = 0.5 if path.name == "teacher.pt" else 0.25 * int(path.stem[-1])
        row = {"speed": speeds, "obstacles": obstacles, "team_size": "2", "episodes": str(episodes)}
        return [
            {
                **row,
                "success_rate": str(sr),
                "sr_ci_low": "0.1",
                "sr_ci_high": "0.9",
                "capture_time_mean": "120",
            }
        ]

    monkeypatch.setattr(hours, "evaluate_checkpoint", fake)
    argv = ["--out", str(tmp_path / "out"), "--speeds", "1.0", "--episodes", "4"]
    argv += [
        "--lineage",
        f"teacher={teacher}",
        "--lineage",
        f"student={run}",
        "--after",
        f"student={teacher}",
    ]
    assert hours.main(argv) == 0
    assert hours.main(argv) == 0  # the second run finds everything in hours.csv
    assert calls == ["teacher.pt", "model_1.pt", "model_2.pt"]
    with open(tmp_path / "out" / "hours.csv") as f:
        rows = list(csv.DictReader(f))
    # The student's clock starts where its teacher's ended: 0.5 h + 0.1 h and 0.5 h + 0.2 h.
    assert [(r["lineage"], float(r["hours"])) for r in rows] == [
        ("teacher", 0.5),
        ("student", 0.6),
        ("student", 0.7),
    ]
    assert (tmp_path / "out" / "hours.png").stat().st_size > 10_000


def test_a_real_checkpoint_is_evaluated_on_the_selection_seed(tmp_path):
    ck = checkpoint(tmp_path / "a.pt", 3600.0, 3)
    rows = hours.evaluate_checkpoint(ck, "0.6", "0", 1, 1, 1)
    assert len(rows) == 1 and rows[0]["episodes"] == "1" and rows[0]["speed"] == "0.6"
    assert 0.0 <= float(rows[0]["success_rate"]) <= 1.0


def test_the_plot_draws_capture_times_and_skips_conditions_without_captures(tmp_path):
    base = {"lineage": "a", "obstacles": "3", "sr_ci_low": "0.0", "sr_ci_high": "0.5"}
    rows = [
        {**base, "hours": "0.5", "speed": "1.4", "success_rate": "0.0", "capture_time_mean": ""},
        {**base, "hours": "1.0", "speed": "1.4", "success_rate": "0.4", "capture_time_mean": "150.0"},
        {**base, "hours": "1.0", "speed": "0.6", "success_rate": "0.4", "capture_time_mean": "nan"},
    ]
    assert hours.plot_hours(rows, tmp_path).stat().st_size > 10_000  # 0.6 m/s: no paper figure either
