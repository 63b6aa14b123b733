"""``--backend ray``: the grid on a local Ray instance writes local's results.csv byte for byte,
also when a Ray worker is killed mid-grid; without Ray the flag fails with the install line."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from psto_mj.evaluate import main
from psto_mj.evaluation import grid
from psto_mj.evaluation.parallel import Backend, map_jobs

# The Ray tests share one xdist worker (scripts/test.sh: --dist loadgroup), so that each module
# starts its Ray instance once.
pytestmark = pytest.mark.xdist_group("ray")

# Short episodes with a large capture radius (some end in capture), as in test_evaluate.py.
GRID = ["--controller", "apf,janosov", "--speeds", "0.3", "--obstacles", "3", "--episode-steps", "40"]
GRID += ["--override", "capture_radius=2.5", "--quiet"]


def _run(out: Path, *args: str) -> str:
    main([*GRID, *args, "--out", str(out)])
    return (out / "results.csv").read_text()


@pytest.fixture(scope="module")
def local_csv(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str]:
    """The grid's results.csv and episodes.jsonl on the local backend, in this process."""
    out = tmp_path_factory.mktemp("local")
    csv = _run(out, "--episodes", "6", "--workers", "1")
    return csv, (out / "episodes.jsonl").read_text()


def test_ray_grid_writes_the_local_results_byte_for_byte(ray_instance, local_csv, tmp_path):
    csv = _run(tmp_path, "--episodes", "6", "--workers", "2", "--backend", "ray")
    assert csv.encode() == local_csv[0].encode()
    assert (tmp_path / "episodes.jsonl").read_text() == local_csv[1]  # every trajectory, too
    assert "| workers, wall-clock | 2 (ray)," in (tmp_path / "report.md").read_text()


def test_a_killed_ray_worker_has_its_jobs_rerun_and_the_grid_completes_identical(
    ray_instance, ray_workers, local_csv, tmp_path, monkeypatch
):
    monkeypatch.setattr(grid, "CHUNK", 2)  # 6 jobs: the kill lands with jobs still to go
    failure: list[BaseException] = []

    def run() -> None:
        try:
            _run(tmp_path, "--episodes", "6", "--workers", "2", "--backend", "ray")
        except BaseException as err:  # noqa: BLE001 (reported below, in the test's thread)
            failure.append(err)

    thread = threading.Thread(target=run)
    thread.start()
    deadline, victims = time.monotonic() + 60, []
    while not victims and thread.is_alive() and time.monotonic() < deadline:
        victims = ray_workers("ray::_run_job")  # a worker busy with a job of this grid
        time.sleep(0.02)
    assert victims, "no Ray worker was seen running a job"
    os.kill(victims[0], signal.SIGKILL)
    # Ray restarts the killed worker and reruns its jobs; on loaded CI cores (two other xdist
    # workers busy) that took over two minutes once, so the bound only catches a real hang.
    thread.join(timeout=600)
    assert not thread.is_alive() and not failure, failure
    assert not Path(f"/proc/{victims[0]}").exists()  # it was killed, mid-job
    assert (tmp_path / "results.csv").read_text() == local_csv[0]
    assert (tmp_path / "episodes.jsonl").read_text() == local_csv[1]  # nothing lost, nothing twice


def _square(x: int) -> int:
    return x * x


def test_ray_map_keeps_job_order_and_raises_a_jobs_own_error(ray_instance):
    ray = Backend("ray")
    squares = map_jobs(_square, list(range(7)), 2, initializer=None, backend=ray)
    assert list(squares) == [x * x for x in range(7)]
    unordered = map_jobs(_square, [3, 1, 2], None, initializer=None, ordered=False, backend=ray)
    assert sorted(unordered) == [1, 4, 9]
    with pytest.raises(TypeError):
        list(map_jobs(_square, [1, "a"], 2, initializer=None, backend=ray))


def test_backend_ray_without_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(SystemExit) as exit_info:
        _run(tmp_path, "--episodes", "1", "--backend", "ray")
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "pip install psto_mj[ray]" in err and "Traceback" not in err
    with pytest.raises(SystemExit):
        _run(tmp_path, "--episodes", "1", "--ray-address", "auto")
    assert "--ray-address: only with --backend ray" in capsys.readouterr().err
    with pytest.raises(ValueError, match="Backend.name must be 'local' or 'ray'"):
        Backend("dask")
