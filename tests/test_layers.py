"""The import layers: each package imports only from its own layer and those below it.

From the bottom: the foundation (geometry, validation, palette, models, perception, comms,
control) -> tasks -> policies -> viz and the CLI helpers -> evaluation -> training ->
sim2real -> the command-line entry modules. Read from the sources with ``ast`` (imports inside
functions count too), so a forbidden import fails here before anyone relies on it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = {  # package -> folder (pyproject.toml's package-dir)
    "psto_mj": REPO / "psto_mj",
    "psto_mj.tasks": REPO / "tasks",
    "psto_mj.policies": REPO / "policies",
    "psto_mj.sim2real": REPO / "sim2real",
    "psto_mj.models": REPO / "models",
}
LAYERS = [
    ("psto_mj", "psto_mj.geometry", "psto_mj.validation", "psto_mj.palette", "psto_mj.models",
     "psto_mj.perception", "psto_mj.comms", "psto_mj.control"),
    ("psto_mj.tasks",),
    ("psto_mj.policies",),
    ("psto_mj.viz", "psto_mj.cli"),
    ("psto_mj.evaluation",),
    ("psto_mj.training",),
    ("psto_mj.sim2real",),
    ("psto_mj.train", "psto_mj.evaluate", "psto_mj.render", "psto_mj.demo", "psto_mj.predictor_train",
     "psto_mj.hours"),
]  # fmt: skip


def layer_of(module: str) -> int:
    """The layer of ``module``: the one whose longest listed prefix matches it."""
    best, rank = -1, None
    for r, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > best:
                best, rank = len(name), r
    if rank is None:
        raise AssertionError(f"{module} belongs to no layer: add it to tests/test_layers.py")
    return rank


def modules() -> dict[str, Path]:
    """Every module of the package, by dotted name (sub-packages mapped from their folders)."""
    out = {}
    for package, folder in SOURCES.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([package, *parts])
            if package == "psto_mj" and parts and f"psto_mj.{parts[0]}" in SOURCES:
                continue
            out[name] = path
    return out


def imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported module) for every ``psto_mj`` import in the file."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            # "from psto_mj import evaluate" imports the module psto_mj.evaluate
            names = [f"{base}.{a.name}" for a in node.names]
            found += [(node.lineno, n if n.rpartition(".")[0] == "psto_mj" else base) for n in names]
    return [(line, name) for line, name in found if name == "psto_mj" or name.startswith("psto_mj.")]


def violations(mods: dict[str, Path]) -> list[str]:
    bad = []
    for module, path in sorted(mods.items()):
        mine = layer_of(module)
        for line, target in imports(path, module):
            if target in mods or any(target.startswith(m + ".") for m in mods):
                theirs = layer_of(target)
            else:
                theirs = layer_of(target.rpartition(".")[0] or target)
            if theirs > mine:
                where = path.relative_to(REPO) if path.is_relative_to(REPO) else path
                bad.append(f"{where}:{line} ({module}, layer {mine}) imports {target} (layer {theirs})")
    return bad


def test_imports_run_one_way_down_the_layers():
    bad = violations(modules())
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_the_check_sees_a_forbidden_import(tmp_path, monkeypatch):
    """The foundation importing a task must be reported (the check can fail)."""
    mods = modules()
    fake = tmp_path / "psto.py"
    fake.write_text("def f():\n    from psto_mj.tasks.config import TaskConfig\n    return TaskConfig\n")
    mods["psto_mj.perception.psto"] = fake
    bad = violations(mods)
    assert len(bad) == 1 and "imports psto_mj.tasks.config" in bad[0]


@pytest.mark.parametrize("module", ["psto_mj.perception.psto", "psto_mj.tasks.pursuit", "psto_mj.train"])
def test_every_module_has_a_layer(module):
    assert module in modules()
    layer_of(module)
