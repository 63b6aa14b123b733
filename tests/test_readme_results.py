"""The published result tables (README and docs/results_log.md) are what the committed
evaluation results say."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEURISTICS = ROOT / "results/heuristics_2v1/results.csv"
POLICY = ROOT / "results/psto_2v1/results.csv"
TABLE_I = ROOT / "results/table1_2v1/results.csv"
LEARNED = "psto,separated,velocity,reactive,psto-1v1,open"
TARGETS_2V1 = (
    "teacher 450=results/teacher_2v1/results.csv",
    "ppo 325=results/psto_2v1/results.csv",
    "ppo 325 seed 1=results/psto_2v1_seed1/results.csv",
)
PINCER_2V1 = ("pincer=results/pincer_2v1/results.csv",)
TARGETS_TABLE_II = (
    "ppo 325=results/table2_psto/results.csv",
    "teacher 450=results/table2_teacher/results.csv",
)
TEACHER_TABLE_II = (
    "teacher=results/table2_teacher_dagger/results.csv",
    "teacher 450=results/table2_teacher/results.csv",
    "ppo 325=results/table2_psto/results.csv",
)
TEACHER_2V1 = (
    "teacher=results/teacher_dagger_2v1/results.csv",
    "teacher 450=results/teacher_2v1/results.csv",
    "pincer=results/pincer_2v1/results.csv",
)
STUDENT_2V1 = (
    "psto=results/student_2v1/results.csv",
    "psto seed 2=results/student_2v1_seed2/results.csv",
    "teacher=results/teacher_dagger_2v1/results.csv",
    "ppo 325=results/psto_2v1/results.csv",
)
TUNED_TEACHER_2V1 = (
    "teacher=results/teacher_tuned_2v1/results.csv",
    "teacher 25=results/teacher_dagger_2v1/results.csv",
    "psto=results/student_2v1/results.csv",
)
TUNED_TEACHER_TABLE_II = (
    "teacher=results/table2_teacher_tuned/results.csv",
    "teacher 25=results/table2_teacher_dagger/results.csv",
    "psto=results/table2_student/results.csv",
)
CIRC_STUDENT_2V1 = (
    "circ r2=results/student_circ_2v1/results.csv",
    "circ r2 seed 2=results/student_circ_2v1_seed2/results.csv",
    "psto=results/student_2v1/results.csv",
    "teacher=results/teacher_tuned_2v1/results.csv",
)
CIRC_STUDENT_TABLE_II = (
    "circ r2=results/table2_student_circ/results.csv",
    "psto=results/table2_student/results.csv",
    "teacher=results/table2_teacher_tuned/results.csv",
)
STUDENT_TABLE_II = (
    "psto=results/table2_student/results.csv",
    "teacher=results/table2_teacher_dagger/results.csv",
)
KEEP_TEAMS_TABLE_II = (
    "keep teams=results/table2_student_keep_teams/results.csv",
    "psto=results/table2_student/results.csv",
    "teacher=results/table2_teacher_tuned/results.csv",
)
KEEP_TEAMS_2V1 = (
    "keep teams=results/student_keep_teams_2v1/results.csv",
    "psto=results/student_2v1/results.csv",
)
KEEP_MIX_TABLE_II = (
    "keep mix=results/table2_student_keep_mix/results.csv",
    "keep teams=results/table2_student_keep_teams/results.csv",
    "psto=results/table2_student/results.csv",
)
FULL_SPEED_2V1 = (
    "psto-full=results/student_full_2v1/results.csv",
    "psto-full seed 2=results/student_full_2v1_seed2/results.csv",
    "psto=results/student_2v1/results.csv",
    "psto seed 2=results/student_2v1_seed2/results.csv",
)
FULL_SPEED_TABLE_II = (
    "psto-full=results/table2_student_full/results.csv",
    "psto=results/table2_student/results.csv",
)
TFULL_TABLE_II = (
    "tfull=results/table2_student_tfull/results.csv",
    "psto-full=results/table2_student_full/results.csv",
    "psto=results/table2_student/results.csv",
)
TFULL_2V1 = (
    "tfull=results/student_tfull_2v1/results.csv",
    "psto-full=results/student_full_2v1/results.csv",
    "psto=results/student_2v1/results.csv",
)
TFULL_2V1_SEED2 = (
    "tfull seed 2=results/student_tfull_2v1_seed2/results.csv",
    "psto-full seed 2=results/student_full_2v1_seed2/results.csv",
)
SHIPPED_2V1 = (
    "psto=results/shipped_2v1/results.csv",
    "psto seed 2=results/student_tfull_2v1_seed2/results.csv",
    "teacher=results/teacher_tuned_2v1/results.csv",
    "first student=results/student_2v1/results.csv",
)
SHIPPED_TABLE_II = (
    "psto=results/table2_shipped/results.csv",
    "teacher=results/table2_teacher_tuned/results.csv",
    "first student=results/table2_student/results.csv",
)
PLANNER_2V1 = (
    "psto+plain=results/student_la_2v1/results.csv",
    "psto+plain seed 2=results/student_la_2v1_seed2/results.csv",
    "full-speed student=results/shipped_2v1/results.csv",
    "full-speed student seed 2=results/student_tfull_2v1_seed2/results.csv",
)
PLANNER_TABLE_II = (
    "psto+plain=results/table2_student_la/results.csv",
    "psto+plain seed 2=results/table2_student_la_seed2/results.csv",
    "full-speed student=results/table2_shipped/results.csv",
    "teacher=results/table2_teacher_tuned/results.csv",
)
SYM_TABLE_II = (
    "psto=results/table2_psto_sym/results.csv",
    "psto seed 2=results/table2_psto_sym_seed2/results.csv",
    "psto+plain=results/table2_student_la/results.csv",
    "psto+plain seed 2=results/table2_student_la_seed2/results.csv",
)
SYM_2V1 = (
    "psto=results/psto_sym_2v1/results.csv",
    "psto seed 2=results/psto_sym_2v1_seed2/results.csv",
    "psto+plain=results/student_la_2v1/results.csv",
    "psto+plain seed 2=results/student_la_2v1_seed2/results.csv",
)
SYM_STUDENT_TABLE_II = (
    "student_sym=results/table2_student_sym/results.csv",
    "student_sym seed 2=results/table2_student_sym_seed2/results.csv",
    "psto=results/table2_psto_sym/results.csv",
    "psto seed 2=results/table2_psto_sym_seed2/results.csv",
)
SYM_STUDENT_2V1 = (
    "student_sym=results/student_sym_2v1/results.csv",
    "student_sym seed 2=results/student_sym_2v1_seed2/results.csv",
    "psto=results/psto_sym_2v1/results.csv",
    "psto seed 2=results/psto_sym_2v1_seed2/results.csv",
)
LOOKAHEAD_TABLE_II = (
    "lookahead=results/table2_lookahead/results.csv",
    "tuned pincer=results/table2_pincer_tuned/results.csv",
    "teacher=results/table2_teacher_tuned/results.csv",
)
LOOKAHEAD_2V1 = (
    "lookahead=results/lookahead_2v1/results.csv",
    "tuned pincer=results/pincer_tuned_2v1/results.csv",
    "teacher=results/teacher_tuned_2v1/results.csv",
)


# The shipped policies' tables are in the README, the earlier policies' in the results log.
PUBLISHED = (ROOT / "README.md", ROOT / "docs/results_log.md")


def published() -> str:
    return "\n".join(path.read_text() for path in PUBLISHED)


def table(*args: str) -> str:
    cmd = [sys.executable, str(ROOT / "scripts/readme_tables.py"), *args]
    result = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return result.stdout.strip()


@pytest.mark.parametrize(
    "args",
    [
        ("heuristics", str(HEURISTICS)),
        ("policy", str(POLICY), "--heuristics", str(HEURISTICS), "--label", "ppo 325"),
        ("heuristics", str(TABLE_I), "--controllers", LEARNED),
    ],
    ids=["heuristics", "policy", "learned"],
)
def test_readme_table_matches_the_committed_results(args):
    text = table(*args)
    assert text.count("\n") == 21  # header, rule and the 20 cells of the 2-vs-1 grid
    assert text in published(), (
        f"README.md / docs/results_log.md out of date: paste "
        f"`python scripts/readme_tables.py {' '.join(args)}`"
    )


def test_readme_ordering_of_table_i_is_the_committed_results():
    text = table("ordering", str(TABLE_I))
    assert text.count("| SR ") == 5 and "CT psto the lowest" in text  # the paper's five claims and CT
    assert text in published(), (
        "README.md is out of date: paste "
        f"`python scripts/readme_tables.py ordering {TABLE_I.relative_to(ROOT)}`"
    )


def test_ordering_counts_every_episode_that_was_not_a_capture():
    """Each method's collisions / timeouts / escapes are its cells' sums, and with its captures
    (and errors) they account for every one of its episodes."""
    from psto_mj.evaluation.report import read_csv

    metrics = read_csv(TABLE_I)
    text = table("ordering", str(TABLE_I))
    for name in {label for label, _ in metrics}:
        mine = [m for (label, _), m in metrics.items() if label == name]
        ends = [sum(getattr(m, k) for m in mine) for k in ("collisions", "timeouts", "escapes", "episodes")]
        captures, errors = sum(m.captures for m in mine), sum(m.errors for m in mine)
        assert captures + sum(ends[:3]) + errors == ends[3] == 3000
        row = text.split(f"| {name} |")[1].split("\n")[0]
        assert f"| {ends[0]} / {ends[1]} / {ends[2]} of {ends[3]} |" in row


CAUSE_ARMS = ("truth=results/heuristics_2v1_truth", "link=results/heuristics_2v1_ideal_link")
CAUSE_ARMS += ("tuned=results/heuristics_2v1_tuned", "evader=results/heuristics_2v1_evader_sense18")


def test_readme_cause_study_is_the_committed_attribution():
    """The README's cause-study table is what the attribution tool makes of the committed arms."""
    arms = [a for arm in CAUSE_ARMS for a in ("--arm", arm)]
    cmd = [sys.executable, "-m", "psto_mj.evaluation.attribution", "results/heuristics_2v1", *arms]
    text = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT).stdout.strip()
    assert text.count("\n| ") >= 20  # the cells more than 15 pp from the paper
    assert text in published(), (
        "README.md is out of date: paste `python -m psto_mj.evaluation.attribution results/heuristics_2v1 "
        + " ".join(arms)
        + "`"
    )


@pytest.mark.parametrize(
    ("runs", "cells"),
    [
        (TARGETS_2V1, 20),
        (PINCER_2V1, 20),
        (TEACHER_2V1, 20),
        (STUDENT_2V1, 20),
        (TARGETS_TABLE_II, 9),
        (TEACHER_TABLE_II, 9),
        (STUDENT_TABLE_II, 9),
        (TUNED_TEACHER_2V1, 20),
        (TUNED_TEACHER_TABLE_II, 9),
        (CIRC_STUDENT_2V1, 20),
        (CIRC_STUDENT_TABLE_II, 9),
        (KEEP_TEAMS_TABLE_II, 9),
        (KEEP_TEAMS_2V1, 20),
        (KEEP_MIX_TABLE_II, 9),
        (LOOKAHEAD_TABLE_II, 9),
        (SYM_TABLE_II, 9),
        (SYM_2V1, 20),
        (SYM_STUDENT_TABLE_II, 9),
        (SYM_STUDENT_2V1, 20),
        (LOOKAHEAD_2V1, 20),
        (FULL_SPEED_2V1, 20),
        (FULL_SPEED_TABLE_II, 9),
        (TFULL_TABLE_II, 9),
        (TFULL_2V1, 20),
        (TFULL_2V1_SEED2, 20),
        (SHIPPED_2V1, 20),
        (SHIPPED_TABLE_II, 9),
        (PLANNER_2V1, 20),
        (PLANNER_TABLE_II, 9),
    ],
    ids=[
        "2v1",
        "pincer-2v1",
        "teacher-2v1",
        "student-2v1",
        "table-ii",
        "teacher-table-ii",
        "student-table-ii",
        "tuned-teacher-2v1",
        "tuned-teacher-table-ii",
        "circ-student-2v1",
        "circ-student-table-ii",
        "keep-teams-table-ii",
        "keep-teams-2v1",
        "keep-mix-table-ii",
        "lookahead-table-ii",
        "sym-table-ii",
        "sym-2v1",
        "sym-student-table-ii",
        "sym-student-2v1",
        "lookahead-2v1",
        "full-speed-2v1",
        "full-speed-table-ii",
        "tfull-table-ii",
        "tfull-2v1",
        "tfull-2v1-seed2",
        "shipped-2v1",
        "shipped-table-ii",
        "planner-2v1",
        "planner-table-ii",
    ],
)
def test_readme_targets_tables_are_the_committed_results(runs, cells):
    text = table("targets", *(f"{label}={ROOT / path}" for label, path in (r.split("=") for r in runs)))
    body, _, summary = text.partition("\n\n")
    assert body.count("\n") == cells + 1  # header, rule, one line a cell
    assert summary.count(f"of {cells} cells") == len(runs)
    assert text in published(), (
        "README.md / docs/results_log.md out of date: paste "
        f"`python scripts/readme_tables.py targets {' '.join(runs)}`"
    )


def test_readme_reading_of_the_hours_plots_capture_times_is_hours_csv():
    """The README's figures for the hours plot's lower row: at 1.4 m/s every point inside 15 % of
    the paper's capture time catches 50 % or less, the six that catch 87.5 % or more take
    148-187 steps (17-48 % over), and at 1.0 m/s 23 of 26 points are inside."""
    import csv
    import math

    from psto_mj.evaluation.paper import ct_matches, paper_value

    with open(ROOT / "docs/hours/hours.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["obstacles"] == "3"]
    points: dict[str, list[tuple[float, float]]] = {"1.0": [], "1.4": []}
    for r in rows:
        points[r["speed"]].append((float(r["success_rate"]), float(r["capture_time_mean"])))
    paper = {speed: paper_value("PSTO", float(speed), 3, 2)[1] for speed in points}
    inside = {s: [(sr, ct) for sr, ct in p if ct_matches(ct, paper[s])] for s, p in points.items()}
    assert max(sr for sr, _ in inside["1.4"]) == 0.5
    high = sorted(ct for sr, ct in points["1.4"] if sr >= 0.875)
    assert len(high) == 6 and (round(high[0]), round(high[-1])) == (148, 187)
    over = [ct / paper["1.4"] - 1 for ct in high]
    assert (math.floor(100 * min(over)), math.floor(100 * max(over))) == (17, 48)
    assert (len(inside["1.0"]), len(points["1.0"])) == (23, 26)
    text = (ROOT / "README.md").read_text()
    assert "The points inside that band catch 50 % or less" in text
    assert "take 148-187 steps, 17-48 % over the paper's 126.3" in text
    assert "At 1.0 m/s 23 of the 26 points" in text


def test_readme_says_how_much_shorter_the_2v1_capture_times_would_have_to_be():
    """The worst cell's cut to bring every capture time within CT_TOLERANCE of the paper's."""
    from psto_mj.evaluation.paper import CT_TOLERANCE, paper_value
    from psto_mj.evaluation.report import read_csv

    worst = []
    for run in ("psto_sym_2v1", "psto_sym_2v1_seed2"):
        cuts = []
        for (_, cell), m in read_csv(ROOT / "results" / run / "results.csv").items():
            paper_ct = paper_value("PSTO", cell.speed, cell.obstacles, cell.team_size)[1]
            cuts.append(1 - (1 + CT_TOLERANCE) * paper_ct / m.capture_time_mean)
        assert len(cuts) == 20
        worst.append(100 * max(cuts))
    sentence = f"would have to be {worst[0]:.1f} % shorter ({worst[1]:.1f} % on\n  seed 2)"
    assert sentence in (ROOT / "README.md").read_text()
