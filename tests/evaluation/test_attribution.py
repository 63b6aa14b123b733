"""The cause study's table: gaps to the paper and the share of each gap an arm closes."""

from __future__ import annotations

import pytest

from psto_mj.evaluation.attribution import gap_rows, main, read_rates, table
from psto_mj.evaluation.report import CSV_COLUMNS


def write_results(directory, rows):
    directory.mkdir()
    lines = [",".join(CSV_COLUMNS)]
    for controller, speed, obstacles, sr, low, high in rows:
        lines.append(f"{controller},{speed},{obstacles},2,150,{sr},{low},{high},120.0,10.0,0,0,0,0")
    (directory / "results.csv").write_text("\n".join(lines) + "\n")
    return directory


# The paper's Table I: APF 100.0 % at 0.8 m/s in the open, 95.8 % with 3 obstacles; Janosov 100.0 %
# at 1.0 m/s in the open.
BASE = [
    ("apf", 0.8, 0, 0.80, 0.73, 0.86),  # 20 pp short of the paper
    ("apf", 0.8, 3, 0.90, 0.84, 0.94),  # 5.8 pp: within the threshold, not listed
    ("janosov", 1.0, 0, 0.70, 0.62, 0.77),  # 30 pp short
]
ARM = [
    ("apf", 0.8, 0, 0.95, 0.90, 0.98),  # closes 15 of 20 pp
    ("apf", 0.8, 3, 0.91, 0.85, 0.95),
    ("janosov", 1.0, 0, 0.73, 0.65, 0.80),  # 3 of 30 pp, within both intervals
]


def test_gap_rows_and_shares_closed(tmp_path):
    base = read_rates(write_results(tmp_path / "base", BASE))
    arm = read_rates(write_results(tmp_path / "arm", ARM))
    rows = gap_rows(base, [arm])
    assert [r.cell[:3] for r in rows] == [("apf", 0.8, 0), ("janosov", 1.0, 0)]
    assert rows[0].gap == pytest.approx(20.0) and rows[0].closed(0) == pytest.approx(0.75)
    assert rows[1].gap == pytest.approx(30.0) and rows[1].closed(0) == pytest.approx(0.1)
    text = table(rows, ["truth"])
    assert "| apf | 0.8 | 0 | 80.0 | 100.0 | +20.0 | 95.0 | 75 % |" in text
    assert "| janosov | 1.0 | 0 | 70.0 | 100.0 | +30.0 | 73.0 | ~10 % |" in text  # ~: not significant
    assert "moves 1 of them towards the paper" in text


def test_cli_writes_the_table_and_rejects_bad_input(tmp_path, capsys):
    base = write_results(tmp_path / "base", BASE)
    arm = write_results(tmp_path / "arm", ARM[:1])  # an arm of one cell: the others show "-"
    out = tmp_path / "table.md"
    assert main([str(base), "--arm", f"truth={arm}", "--out", str(out)]) == 0
    assert "| janosov | 1.0 | 0 | 70.0 | 100.0 | +30.0 | - | - |" in out.read_text()
    for argv, message in [
        ([str(base)], "at least one --arm"),
        ([str(base), "--arm", "truth"], "expected NAME=DIR"),
        ([str(base), "--arm", f"x={tmp_path / 'nowhere'}"], "does not exist"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2 and message in capsys.readouterr().err
    other = write_results(tmp_path / "other", [("apf", 1.6, 9, 0.2, 0.1, 0.3)])
    with pytest.raises(SystemExit):
        main([str(base), "--arm", f"o={other}"])
    assert "has no cell of the base" in capsys.readouterr().err


def test_a_tuned_heuristic_counts_as_its_controller_and_duplicates_are_refused(tmp_path):
    tuned = [(f"{c}@tuned", *rest) for c, *rest in ARM]
    rates = read_rates(write_results(tmp_path / "tuned", tuned))
    assert rates == read_rates(write_results(tmp_path / "plain", ARM))
    both = write_results(tmp_path / "both", ARM + tuned)
    with pytest.raises(ValueError, match="two rows for apf at 0.8 m/s, 0 obstacles"):
        read_rates(both)
