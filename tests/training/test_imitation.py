"""The student-against-labeller error on the states the student flies into."""

from __future__ import annotations

import pytest

from psto_mj.policies.learned import shipped_policy_path
from psto_mj.training.curriculum import Stage
from psto_mj.training.imitation import imitation_error, main

STAGE = Stage(team_size=2, speed=(1.4, 1.4), obstacles=(3, 3), capture_radius=1.4)
TASK = {"episode_steps": 25}
VP = 0.8  # the task's default speed limit, m/s


@pytest.fixture(scope="module")
def student() -> str:
    return str(shipped_policy_path())


def test_a_policy_labelled_by_itself_has_no_error(student):
    """The label is the student's own command (up to the float16 the rows store the PSTO in)."""
    row = imitation_error(student, student, STAGE, 1, TASK)
    assert row["rows"] == 2 * 25
    assert row["mse"] < 1e-4
    assert row["off_direction"] == 0.0
    assert row["student_speed"] == pytest.approx(row["label_speed"], abs=1e-3)


def test_hover_labels_make_the_error_the_students_own_speed(student):
    """Hover's labels are all zero: every command is off-direction and the error (per component,
    in speed-limit units) is half the mean squared speed, at least half the squared mean speed
    (Jensen)."""
    row = imitation_error(student, "hover", STAGE, 1, TASK)
    assert row["label_speed"] == 0.0
    assert row["off_direction"] == 1.0
    assert 0.0 < row["student_speed"] <= VP + 1e-9
    assert (row["student_speed"] / VP) ** 2 / 2 <= row["mse"] <= 0.5 + 1e-9


def test_same_seed_same_error(student):
    a = imitation_error(student, "pincer", STAGE, 1, TASK, seed=3)
    b = imitation_error(student, "pincer", STAGE, 1, TASK, seed=3)
    assert a == b
    assert a["mse"] > 1e-3  # the student is not the pincer


def test_cli_rejects_bad_flags_with_a_usage_error(student, capsys):
    for argv in ([student, "pincer", "--team-sizes", ""], [student, "pincer", "--episodes", "0"]):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2
    assert "--episodes must be at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["no/such/policy.pt", "pincer", "--episodes", "1"])
    assert exit_.value.code == 2


def test_cli_prints_one_row_per_team_size(student, capsys):
    assert (
        main(
            [student, "hover", "--team-sizes", "2", "--episodes", "1", "--speed", "1.4"]
            + ["--override", "episode_steps=25", "--json"]
        )
        == 0
    )
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and '"team_size": 2' in out[0] and '"off_direction": 1.0' in out[0]
