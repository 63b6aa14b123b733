"""``--failure-figures``: the failed episodes of a grid are drawn, and the render command written
beside each flies that very episode again."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from psto_mj.evaluate import main
from psto_mj.render import main as render_main


def test_failed_episodes_are_drawn_and_their_render_commands_fly_them_again(tmp_path: Path, capsys) -> None:
    out = tmp_path / "eval"
    main([
        "--controller", "janosov,apf", "--speeds", "1.6", "--obstacles", "3", "--team-sizes", "2",
        "--episodes", "4", "--workers", "1", "--episode-steps", "60", "--protocol", "paper",
        "--override", "evader.brake=true", "--failure-figures", "1", "--out", str(out), "--quiet",
    ])  # fmt: skip
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    index = (out / "failures" / "index.md").read_text()
    commands = [line for line in index.splitlines() if line.startswith("python -m psto_mj.render")]
    failed = {}
    for r in records:
        if r["outcome"] != "capture":
            failed.setdefault(r["controller"], r)
    assert failed and len(commands) == len(failed)  # the first failure of each controller's cell
    assert "| NO |" not in index
    for command in commands:
        argv = shlex.split(command)[3:]
        name = argv[argv.index("--out") + 1]
        controller = argv[argv.index("--controller") + 1]
        record = failed[controller]
        assert (out / "failures" / name).stat().st_size > 10_000
        assert f"--seed {record['seed']}" in command
        # The heuristics flew the paper protocol (exact states) with the braking evader: the
        # command says so, and flying it again ends as the grid's episode did.
        assert "--override perception=false" in command and "--override evader.brake=true" in command
        argv[argv.index("--out") + 1] = str(tmp_path / name)
        capsys.readouterr()
        assert render_main(argv) == 0
        assert f"{record['steps']} steps, outcome {record['outcome']}" in capsys.readouterr().out


def test_a_negative_count_is_refused(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as err:
        main(["--controller", "apf", "--failure-figures", "-1", "--out", str(tmp_path)])
    assert err.value.code == 2 and "--failure-figures: must be an integer >= 0" in capsys.readouterr().err
