"""``python -m psto_mj.evaluate``: determinism, learned policies, outputs and input errors.

Episodes are cut to a few seconds (``--episode-steps``) with a large capture radius, so that
some end in capture and the tiny grids still tell runs apart.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from psto_mj import evaluate
from psto_mj.evaluate import CSV_COLUMNS, Condition, episode_seed, main
from psto_mj.evaluation import grid

SHORT = ["--episode-steps", "40", "--override", "capture_radius=2.5", "--quiet"]
TINY = ["--speeds", "0.3", "--obstacles", "3", "--episodes", "3", *SHORT]


def _run(tmp_path: Path, name: str, *args: str) -> Path:
    out = tmp_path / name
    main([*args, "--out", str(out)])
    return out


def test_seed_depends_on_condition_and_episode_only() -> None:
    c = Condition(1.2, 3, 2)
    assert episode_seed(c, 4) == episode_seed(Condition(1.2, 3, 2), 4)
    assert len({episode_seed(c, i) for i in range(100)}) == 100
    assert episode_seed(c, 0) != episode_seed(Condition(1.0, 3, 2), 0) != episode_seed(c, 0, base_seed=1)


def test_csv_leaves_capture_time_blank_without_captures(tmp_path: Path) -> None:
    spec = evaluate.ControllerSpec("apf", "apf", "APF")
    cond = Condition(0.8, 3, 2)
    rec = [evaluate.EpisodeRecord("apf", 0.8, 3, 2, i, 0, "timeout", 300, 0.0) for i in range(2)]
    evaluate.write_csv(tmp_path / "r.csv", evaluate.summarize([spec], [cond], rec))
    row = (tmp_path / "r.csv").read_text().splitlines()[1]
    assert row == "apf,0.8,3,2,2,0.000000,0.000000,0.657620,,,0,0,2,0"


def test_two_runs_and_worker_counts_give_identical_outputs(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(grid, "CHUNK", 1)  # workers then interleave episodes of one environment
    args = ["--controller", "apf,janosov", "--compare", *TINY]
    # Two runs, in this process and on two spawned workers (which share the episodes of each env).
    a = _run(tmp_path, "a", *args, "--workers", "1")
    b = _run(tmp_path, "b", *args, "--workers", "2")
    csv = (a / "results.csv").read_text()
    assert csv == (b / "results.csv").read_text()
    # Per-episode returns depend on every step, so equal files mean equal trajectories.
    eps = (a / "episodes.jsonl").read_text()
    assert eps == (b / "episodes.jsonl").read_text()

    lines = csv.splitlines()
    assert lines[0].split(",") == CSV_COLUMNS and len(lines) == 3
    records = [json.loads(line) for line in eps.splitlines()]
    outcomes = {r["outcome"] for r in records}
    assert "capture" in outcomes and outcomes <= {"capture", "timeout", "collision", "escape"}
    # Paired comparison: both controllers met the same three seeds.
    seeds = {ctrl: [r["seed"] for r in records if r["controller"] == ctrl] for ctrl in ("apf", "janosov")}
    assert seeds["apf"] == seeds["janosov"] == [episode_seed(Condition(0.3, 3, 2), i) for i in range(3)]

    report = (a / "report.md").read_text()
    assert "python -m psto_mj.evaluate --controller apf,janosov" in report
    assert "| 0.3 | 3 |" in report and "paper: APF" not in report  # the paper has no 0.3 m/s cell
    assert (a / "success_rate.png").stat().st_size > 0 and (a / "capture_time.png").stat().st_size > 0

    # The report and CSV can be rebuilt from the episode lines alone.
    rebuilt = tmp_path / "rebuilt"
    main(["--rebuild", str(a), "--out", str(rebuilt), "--quiet"])
    assert (rebuilt / "results.csv").read_text() == csv


def test_runs_made_apart_merge_into_the_run_made_together(tmp_path: Path) -> None:
    """``--merge``: APF and Janosov evaluated apart give, merged, the CSV of one run of both; the
    CSV reads back as it was written; a merged run can itself be merged."""
    from psto_mj.evaluation.report import read_csv, write_csv

    both = _run(tmp_path, "both", "--controller", "apf,janosov", "--compare", *TINY, "--workers", "1")
    apf = _run(tmp_path, "apf", "--controller", "apf", *TINY, "--workers", "1")
    jan = _run(tmp_path, "jan", "--controller", "janosov", *TINY, "--workers", "1")
    merged = _run(tmp_path, "merged", "--merge", f"{apf},{jan}", "--quiet")
    csv = (both / "results.csv").read_text()
    assert (merged / "results.csv").read_text() == csv
    write_csv(tmp_path / "again.csv", read_csv(both / "results.csv"))
    assert (tmp_path / "again.csv").read_text() == csv
    report = (merged / "report.md").read_text()
    assert f"Merged from `{apf}` (apf)" in report and "| apf SR % | apf CT | janosov SR %" in report
    run = json.loads((merged / "run.json").read_text())
    assert [c["label"] for c in run["controllers"]] == ["apf", "janosov"] and run["episodes"] == 3
    hover = _run(tmp_path, "hover", "--controller", "hover", *TINY, "--workers", "1")
    again = _run(tmp_path, "again", "--merge", str(merged), "--merge", str(hover), "--quiet")
    assert (again / "results.csv").read_text().splitlines()[1:3] == csv.splitlines()[1:3]


def test_merging_runs_that_are_not_one_grid_fails(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    apf = _run(tmp_path, "apf", "--controller", "apf", *TINY, "--workers", "1")
    seed1 = _run(tmp_path, "seed1", "--controller", "janosov", *TINY, "--workers", "1", "--seed", "1")
    other = _run(tmp_path, "other", "--controller", "janosov", "--speeds", "1.0", *TINY[2:], "--workers", "1")
    for argv, message in [
        ([f"{apf},{seed1}"], f"--merge: {seed1} has seed = 1, {apf} has seed = 0: not one grid"),
        ([f"{apf},{other}"], f"--merge: {other} and {apf} evaluate different conditions"),
        ([f"{apf},{apf}"], f"--merge: {apf}: controller 'apf' is in two of the runs"),
        ([str(tmp_path)], f"--merge: {tmp_path} needs the run.json and results.csv of an evaluation run"),
        ([str(apf), "--table", "paper-1"], "--merge: no run has psto, angelani, janosov, open, psto-1v1"),
    ]:
        line = _usage_error(capsys, ["--merge", *argv, "--out", str(tmp_path / "m")])
        assert message in line, line
    assert not (tmp_path / "m").exists()


def test_team_sizes_give_a_table_ii_layout(tmp_path: Path) -> None:
    grid = ["--speeds", "1.0", "--obstacles", "0", "--team-sizes", "2,3", "--episodes", "1"]
    out = _run(tmp_path, "t", "--controller", "hover", *grid, *SHORT, "--workers", "1")
    rows = (out / "results.csv").read_text().splitlines()[1:]
    assert [r.split(",")[3] for r in rows] == ["2", "3"]
    report = (out / "report.md").read_text()
    assert "## Table II layout, evader at 1.0 m/s" in report and "| 0 | 3-vs-1 |" in report


@pytest.fixture(scope="module")
def tiny_policies(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """An untrained actor as ONNX and as a minimal checkpoint (the keys LearnedPolicy requires)."""
    import torch

    from psto_mj.policies.learned import CHECKPOINT_FORMAT, LearnedPolicy

    d = tmp_path_factory.mktemp("policies")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = LearnedPolicy.untrained(0)
    onnx = policy.export_onnx(d / "tiny.onnx")
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "actor_cfg": policy.actor_cfg,
        "actor_state_dict": policy.actor.state_dict(),
        "psto": dataclasses.asdict(policy.psto),
        "max_speed": policy.max_speed,
    }
    torch.save(ckpt, d / "tiny.pt")
    return onnx, d / "tiny.pt"


def test_trained_policy_paths_load_and_run(tmp_path: Path, tiny_policies: tuple[Path, Path]) -> None:
    onnx, pt = tiny_policies
    args = ["--controller", str(onnx), "--controller", str(pt), "--speeds", "1.0", "--obstacles", "0"]
    out = _run(tmp_path, "learned", *args, "--episodes", "2", *SHORT, "--workers", "1")
    rows = [r.split(",") for r in (out / "results.csv").read_text().splitlines()[1:]]
    assert [r[0] for r in rows] == ["tiny", "tiny'"]  # labels from the file names, kept distinct
    assert all(r[4] == "2" for r in rows)
    report = (out / "report.md").read_text()
    assert "## Table I layout, 2-vs-1 — tiny'" in report
    assert "paper: PSTO SR" in report  # trained policies are compared with the paper's PSTO column


def test_a_policy_path_at_full_speed_is_its_own_row(tmp_path: Path, tiny_policies: tuple[Path, Path]) -> None:
    _, pt = tiny_policies
    args = [
        "--controller",
        f"{pt},{pt}+full,{pt}+mean",
        "--speeds",
        "1.0",
        "--obstacles",
        "0",
        "--episodes",
        "1",
    ]
    out = _run(tmp_path, "full", *args, *SHORT, "--workers", "1")
    rows = [r.split(",") for r in (out / "results.csv").read_text().splitlines()[1:]]
    assert [r[0] for r in rows] == ["tiny", "tiny+full", "tiny+mean"]
    run = json.loads((out / "run.json").read_text())
    assert [c["source"] for c in run["controllers"][1:]] == [f"{pt.resolve()}{x}" for x in ("+full", "+mean")]


def test_an_ensemble_is_one_row_its_members_resolved(
    tmp_path: Path, tiny_policies: tuple[Path, Path]
) -> None:
    _, pt = tiny_policies
    args = [
        "--controller",
        f"{pt}&{pt}+mean,{pt}+mean",
        "--speeds",
        "1.0",
        "--obstacles",
        "0",
        "--episodes",
        "2",
    ]
    out = _run(tmp_path, "ensemble", *args, *SHORT, "--workers", "1")
    rows = [r.split(",") for r in (out / "results.csv").read_text().splitlines()[1:]]
    assert [r[0] for r in rows] == ["tiny&tiny+mean", "tiny+mean"]
    # Its workers build it from absolute paths, and a policy averaged with itself flies as it does.
    run = json.loads((out / "run.json").read_text())
    assert run["controllers"][0]["source"] == f"{pt.resolve()}&{pt.resolve()}+mean"
    assert rows[0][5:] == rows[1][5:]


def _usage_error(capsys: pytest.CaptureFixture, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--controller", "nosuch"], "--controller nosuch: unknown controller 'nosuch'"),
        (["--controller", "apf+full"], "--controller apf+full: apf+full: +full applies to a learned policy"),
        (["--controller", "apf+mean"], "--controller apf+mean: apf+mean: +mean applies to a learned policy"),
        (["--controller", "psto&apf"], "--controller psto&apf: apf: an ensemble averages PSTO policies"),
        (["--controller", "apf", "--speeds", ""], "--speeds: empty list"),
        (["--controller", "apf", "--speeds", "0.8,,1.0"], "--speeds: empty list or empty item"),
        (["--controller", "apf", "--speeds", "fast"], "--speeds: 'fast' is not a number"),
        (["--controller", "apf", "--speeds", "3.0"], "--speeds: TaskConfig.evader_speed must be a number in"),
        (["--controller", "apf", "--obstacles", "1.5"], "--obstacles: '1.5' is not an integer"),
        (["--controller", "apf", "--obstacles", "12"], "--obstacles: TaskConfig.num_obstacles must be"),
        (["--controller", "apf", "--team-sizes", "5"], "--team-sizes: TaskConfig.num_pursuers must be"),
        (["--controller", "apf", "--episodes", "0"], "--episodes: must be an integer >= 1, got 0"),
        (["--controller", "apf", "--workers", "0"], "--workers: must be an integer >= 1, got 0"),
        (["--controller", "apf", "--override", "nosuch=1"], "--override: unknown TaskConfig option 'nosuch'"),
        (["--controller", "apf", "--override", "nosuch"], "--override 'nosuch': expected KEY=VALUE"),
        (["--rebuild", "."], "--rebuild: . needs the run.json and episodes.jsonl of a run"),
        (
            ["--controller", "apf", "--episode-steps", "0"],
            "--episode-steps: TaskConfig.episode_steps must be",
        ),
        (
            ["--controller", "missing.onnx"],
            "--controller missing.onnx: policy file missing.onnx does not exist",
        ),
        ([], "--controller: give one or more of angelani, apf"),
        (
            ["--table", "paper-1", "--controller", "apf"],
            "--table paper-1 sets the controllers (psto,angelani",
        ),
    ],
)
def test_bad_input_fails_before_any_episode(
    args: list[str],
    message: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(evaluate, "run_grid", lambda *a, **k: pytest.fail("an episode ran"))
    line = _usage_error(capsys, [*args, "--out", str(tmp_path / "o")])
    assert message in line
    assert not (tmp_path / "o").exists()


def test_text_file_as_policy(tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch) -> None:
    monkeypatch.setattr(evaluate, "run_grid", lambda *a, **k: pytest.fail("an episode ran"))
    for name in ("notes.txt", "fake.pt", "fake.onnx"):
        path = tmp_path / name
        path.write_text("not a policy\n")
        line = _usage_error(capsys, ["--controller", f"apf,{path}", "--out", str(tmp_path / "o")])
        assert f"--controller {path}: " in line and "not a" in line


def test_module_entry_point_exits_2_without_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "psto_mj.evaluate",
            "--controller",
            "apf",
            "--speeds",
            "",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "error: --speeds: empty list" in proc.stderr


def test_a_heuristic_with_tuned_parameters_is_its_own_row_beside_the_paper_column(tmp_path: Path) -> None:
    """``apf@FILE`` runs APF with the file's parameters under the label ``apf@<stem>``, compared
    with the paper's APF column; different parameters give a different row than the defaults."""
    tuned = tmp_path / "mine.json"
    params = {"spacing_radius": 3.0, "repulsion.rho0": 1.0, "repulsion.rho_unit": 0.3}
    tuned.write_text(json.dumps({"format": 1, "controllers": {"apf": {"params": params}}}))
    grid = ["--speeds", "0.8", "--obstacles", "3", "--episodes", "4", "--workers", "1", *SHORT[:-1]]
    out = _run(tmp_path, "t", "--controller", f"apf,apf@{tuned}", *grid, "--compare", "--quiet")
    rows = [r.split(",") for r in (out / "results.csv").read_text().splitlines()[1:]]
    assert [r[0] for r in rows] == ["apf", "apf@mine"]
    run = json.loads((out / "run.json").read_text())
    assert [c["paper"] for c in run["controllers"]] == ["APF", "APF"]
    assert run["controllers"][1]["source"] == f"apf@{tuned.resolve()}"
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    returns = {
        name: [r["episode_return"] for r in records if r["controller"] == name]
        for name in ("apf", "apf@mine")
    }
    assert returns["apf"] != returns["apf@mine"]


def test_paper_protocol_gives_heuristics_exact_states_and_leaves_learned_policies_alone(
    tmp_path: Path, tiny_policies: tuple[Path, Path]
) -> None:
    """``--protocol paper`` = perception off for the heuristics only: APF's episodes equal a run
    with ``--override perception=false``, a policy's equal the onboard run's."""
    onnx = str(tiny_policies[0])
    grid = ["--speeds", "0.8", "--obstacles", "3", "--episodes", "3", "--workers", "1", *SHORT]

    def episodes(out: Path, name: str) -> list[dict]:
        lines = (out / "episodes.jsonl").read_text().splitlines()
        return [r for r in map(json.loads, lines) if r["controller"] == name]

    paper = _run(tmp_path, "paper", "--controller", f"apf,{onnx}", "--protocol", "paper", *grid)
    truth = _run(tmp_path, "truth", "--controller", "apf", "--override", "perception=false", *grid)
    onboard = _run(tmp_path, "onboard", "--controller", f"apf,{onnx}", *grid)
    assert episodes(paper, "apf") == episodes(truth, "apf") != episodes(onboard, "apf")
    assert episodes(paper, "tiny") == episodes(onboard, "tiny")
    run = json.loads((paper / "run.json").read_text())
    assert run["protocol"] == "paper"
    assert run["controllers"][0]["task_overrides"] == {"perception": False}
    assert "heuristics on exact states" in (paper / "report.md").read_text()


def test_runtime_onnx_flies_the_learned_controllers_on_onnx_runtime(
    tmp_path: Path, tiny_policies: tuple[Path, Path], monkeypatch
) -> None:
    """``--runtime onnx``: a learned controller acts through ONNX Runtime (run.json and the report
    say so, ``--rebuild`` reads it back), a heuristic as before; the episodes are those of the torch
    run, the commands being the same to float rounding."""
    pt = str(tiny_policies[1])
    cells = ["--speeds", "0.8", "--obstacles", "3", "--episodes", "3", "--workers", "1", *SHORT]
    import psto_mj.policies as policies

    built, make = [], policies.make_controller

    def spy(name: str, runtime: str = "torch"):
        controller = make(name, runtime)
        built.append((name, runtime, getattr(controller, "_session", None) is not None))
        return controller

    monkeypatch.setattr(policies, "make_controller", spy)
    torch_run = _run(tmp_path, "torch", "--controller", f"apf,{pt}", *cells)
    onnx_run = _run(tmp_path, "onnx", "--controller", f"apf,{pt}", "--runtime", "onnx", *cells)
    source = str(Path(pt).resolve())
    # What each episode job built (one worker: in this process): on ONNX Runtime or not.
    assert (source, "onnx", True) in built and (source, "torch", False) in built

    def rows(out: Path) -> list[tuple]:
        lines = (out / "episodes.jsonl").read_text().splitlines()
        return [
            (r["controller"], r["seed"], r["outcome"], r["steps"], r["episode_return"])
            for r in map(json.loads, lines)
        ]

    for a, b in zip(rows(torch_run), rows(onnx_run), strict=True):
        assert a[:4] == b[:4] and a[4] == pytest.approx(b[4], abs=1e-3)
    run = json.loads((onnx_run / "run.json").read_text())
    assert [c.get("runtime") for c in run["controllers"]] == [None, "onnx"]
    assert f"tiny = `{source}` (on ONNX Runtime)" in (onnx_run / "report.md").read_text()
    assert "ONNX Runtime" not in (torch_run / "report.md").read_text()
    main(["--rebuild", str(onnx_run), "--out", str(tmp_path / "rebuilt"), "--quiet"])
    assert "(on ONNX Runtime)" in (tmp_path / "rebuilt" / "report.md").read_text()
    with pytest.raises(SystemExit):
        main(["--controller", "apf", "--runtime", "tensorrt", *cells, "--out", str(tmp_path / "bad")])


def test_the_1v1_ablation_flies_the_shipped_policy_alone_in_the_same_layouts(tmp_path: Path) -> None:
    """``psto-1v1`` = the shipped policy in a one-pursuer task, on the condition's episode seeds:
    its episode equals one run by hand, its row keeps the team size of the cell and the paper's
    1-vs-1 column."""
    from psto_mj.policies import make_controller
    from psto_mj.policies.rollout import run_episode
    from psto_mj.tasks import make_env

    grid = ["--speeds", "1.0", "--obstacles", "3", "--episodes", "1", "--workers", "1", *SHORT]
    out = _run(tmp_path, "solo", "--controller", "psto-1v1", *grid)
    record = json.loads((out / "episodes.jsonl").read_text().splitlines()[0])
    assert record["controller"] == "psto-1v1" and record["team_size"] == 2
    run = json.loads((out / "run.json").read_text())
    assert run["controllers"][0]["paper"] == "1-vs-1"
    shipped = make_controller("psto")  # it trained behind the collision guard and flies behind it
    assert run["controllers"][0]["task_overrides"] == {"num_pursuers": 1, **shipped.task_overrides}

    steps = int(SHORT[SHORT.index("--episode-steps") + 1])
    env = make_env(1, 3, 1.0, seed=0, episode_steps=steps, capture_radius=2.5, **shipped.task_overrides)
    by_hand = run_episode(env, shipped, seed=episode_seed(Condition(1.0, 3, 2), 0))
    assert env.task.config.num_pursuers == 1
    assert (by_hand.outcome, by_hand.steps) == (record["outcome"], record["steps"])
    assert round(by_hand.episode_return, 4) == record["episode_return"]


def test_a_paper_table_sets_its_controllers_and_grid_and_draws_a_figure_per_speed(tmp_path: Path) -> None:
    """``--table paper-2`` is Table II's grid (psto, 2.0 m/s, 2-4 pursuers) side by side with the
    paper; an axis given as a flag narrows it."""
    out = _run(
        tmp_path, "t2", "--table", "paper-2", "--obstacles", "0", "--episodes", "1", "--workers", "1", *SHORT
    )
    run = json.loads((out / "run.json").read_text())
    assert run["table"] == "paper-2" and run["compare"] is True
    assert [c["label"] for c in run["controllers"]] == ["psto"]
    assert run["conditions"] == [[2.0, 0, 2], [2.0, 0, 3], [2.0, 0, 4]]
    assert (out / "speed_2.png").stat().st_size > 10_000
    assert "![speed_2.png](speed_2.png)" in (out / "report.md").read_text()
    plain = _run(tmp_path, "plain", "--controller", "hover", *TINY)
    assert not list(plain.glob("speed_*.png"))  # only a paper table draws them
    assert "table" not in json.loads((plain / "run.json").read_text())


def test_a_user_override_changes_what_a_controller_sets_itself() -> None:
    """A policy's own task (its collision guard) comes first and ``--override`` on top: the user's
    ``guard.time_constant`` is flown, not silently replaced by the policy's guard."""
    from psto_mj.control.guard import GuardConfig
    from psto_mj.policies.base import controller_task
    from psto_mj.tasks import make_config

    own = {"guard": {"enabled": True, "margin": 0.15, "time_constant": 1.0}}
    flown = make_config(2, 3, 1.0, **controller_task(own, {"guard.time_constant": 0.5}))
    assert flown.guard == GuardConfig(enabled=True, margin=0.15, time_constant=0.5)
    assert make_config(2, 3, 1.0, **controller_task(own, {})).guard.time_constant == 1.0
    off = make_config(2, 3, 1.0, **controller_task(own, {"guard": {"enabled": False}}))
    assert off.guard == GuardConfig(enabled=False, margin=0.15, time_constant=1.0)
    # A whole section on both sides merges field by field: the policy's guard stays on.
    whole = make_config(2, 3, 1.0, **controller_task(own, {"guard": {"time_constant": 0.5}}))
    assert whole.guard == GuardConfig(enabled=True, margin=0.15, time_constant=0.5)
    assert own == {"guard": {"enabled": True, "margin": 0.15, "time_constant": 1.0}}  # not changed


def test_the_report_marks_capture_times_far_from_the_papers_and_counts_the_close_ones(tmp_path: Path) -> None:
    """Written from a committed grid: the report's count of capture times within 15 % of the
    paper's is the README's (9 of 20 for the shipped policy), and each † cell is more than 15 % off."""
    from psto_mj.evaluation import report as reports

    committed = Path(__file__).resolve().parents[2] / "results/psto_sym_2v1"  # episodes not committed
    run = json.loads((committed / "run.json").read_text())
    metrics = reports.read_csv(committed / "results.csv")
    specs, conds = reports.run_specs(run), reports.run_conditions(run)
    reports.write_report(tmp_path / "report.md", run, specs, conds, metrics, [])
    report = (tmp_path / "report.md").read_text()
    assert "mean Δ CT +18.8 steps over 20 cells, CT within 15 % of the paper's in 9 of them" in report
    cells = [line.split(" | ") for line in report.splitlines() if line.startswith("| 1.6 | ")]
    # 1.6 m/s: 153.6 / 152.9 / 160.4 / 154.5 steps against 126.9 / 126.9 / 124.4 / 122.7.
    assert [c[-1].rstrip(" |") for c in cells[:4]] == [
        "+26.7 (+21.0 %) †",
        "+26.1 (+20.5 %) †",  # from results.csv's rounded mean
        "+36.0 (+29.0 %) †",
        "+31.8 (+25.9 %) †",
    ]
    row = next(line for line in report.splitlines() if line.startswith("| 0.8 | 3 | "))
    assert row.endswith("| 122.1 | -0.4 (-0.3 %) |")  # within 15 %: no mark
