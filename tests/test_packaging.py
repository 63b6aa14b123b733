"""A non-editable install ships the card's folders inside ``psto_mj`` and renders from anywhere."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """``pip install --no-deps --target`` of a wheel built from the repository."""
    root = tmp_path_factory.mktemp("pkg")
    wheels, target, src = root / "wheels", root / "site", root / "src"
    # Build from a copy: setuptools writes build/ and *.egg-info next to the sources.
    skip = shutil.ignore_patterns(
        ".git", ".venv", "runs", "build", "*.egg-info", "__pycache__", "results", "tests"
    )
    shutil.copytree(REPO, src, ignore=skip)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(src)],
        check=True,
        cwd=root,
        capture_output=True,
    )
    wheel = next(wheels.glob("psto_mj-*.whl"))
    subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(target), str(wheel)], check=True, capture_output=True
    )
    return target


def run_outside(target: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """Python without ``site`` (so the development checkout's editable hook is not loaded), seeing
    only the installed copy and the dependencies."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), sysconfig.get_paths()["purelib"]]))
    return subprocess.run(
        [sys.executable, "-S", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


def test_layout_maps_into_psto_mj_only(installed):
    top = {p.name for p in installed.iterdir() if not p.name.endswith(".dist-info")} - {"bin"}
    assert top == {"psto_mj"}  # no generic "tasks", "policies", ... in site-packages (bin: scripts)
    pkg = installed / "psto_mj"
    for sub in (
        "tasks",
        "policies",
        "sim2real",
        "models",
        "perception",
        "comms",
        "control",
        "training",
        "evaluation",
        "viz",
    ):
        assert (pkg / sub / "__init__.py").is_file(), sub
    assert (pkg / "models" / "quadrotor.xml").is_file()
    assert (pkg / "data" / "evader_lstm.npz").is_file()


def test_installed_copy_imports_and_finds_its_data(installed, tmp_path):
    code = (
        "import importlib.resources as r, psto_mj, psto_mj.tasks, psto_mj.policies, psto_mj.sim2real;"
        "print(psto_mj.__file__); print(r.files('psto_mj.models') / 'quadrotor.xml')"
    )
    r = run_outside(installed, tmp_path, "-c", code)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split()
    assert all(line.startswith(str(installed)) for line in lines), lines
    assert Path(lines[1]).is_file()


def test_render_from_outside_the_repository(installed, tmp_path):
    r = run_outside(
        installed,
        tmp_path,
        "-m",
        "psto_mj.render",
        "--controller",
        "janosov",
        "--pursuers",
        "2",
        "--obstacles",
        "3",
        "--evader-speed",
        "0.0",
        "--seed",
        "0",
        "--out",
        "ep.mp4",
        "--camera",
        "top",
        "--width",
        "160",
        "--height",
        "120",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr[-2000:]
    import av

    with av.open(str(tmp_path / "ep.mp4")) as video:
        frames = sum(1 for _ in video.decode(video=0))
    steps = int(r.stdout.split(":")[1].split()[0])
    assert frames == steps + 1 > 10  # every control step, plus the initial frame


CONSOLE_SCRIPTS = {
    "psto-demo": "psto_mj.demo",
    "psto-train": "psto_mj.train",
    "psto-evaluate": "psto_mj.evaluate",
    "psto-render": "psto_mj.render",
    "psto-replay": "psto_mj.sim2real.replay",
    "psto-log": "psto_mj.sim2real.logio",
    "psto-record": "psto_mj.sim2real.recorder",
    "psto-train-predictor": "psto_mj.predictor_train",
    "psto-export-policy": "psto_mj.policies.learned",
}


def test_wheel_installs_a_console_script_for_every_entry_module(installed):
    for name in CONSOLE_SCRIPTS:
        assert (installed / "bin" / name).is_file(), name


@pytest.mark.parametrize("name", ["psto-train", "psto-evaluate", "psto-replay"])
def test_console_scripts_run_like_their_modules(name):
    script = Path(sys.executable).parent / name
    assert script.is_file(), f"{name} missing: reinstall with bash scripts/setup.sh"
    by_script = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120)
    by_module = subprocess.run(
        [sys.executable, "-m", CONSOLE_SCRIPTS[name], "--help"], capture_output=True, text=True, timeout=120
    )
    assert by_script.returncode == 0 and by_module.returncode == 0, by_script.stderr[-500:]
    # Same parser; only the program name in the usage line may differ.
    assert by_script.stdout.splitlines()[1:] == by_module.stdout.splitlines()[1:]
