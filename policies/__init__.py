"""Pursuer controllers: heuristics and learned policies, by name or path."""

from __future__ import annotations

from pathlib import Path

from psto_mj.policies.base import Controller
from psto_mj.policies.heuristics import HEURISTICS, is_heuristic, make_heuristic

LEARNED_NAME = "psto"
TEACHER_NAME = "teacher"
"""The shipped privileged-state teacher (acts on exact states of every entity)."""


def controller_names() -> list[str]:
    """Names :func:`make_controller` accepts besides file paths."""
    return [*sorted(HEURISTICS), LEARNED_NAME, TEACHER_NAME]


def controller_help() -> str:
    """One line for ``--controller`` flags."""
    return (
        f"controller: {', '.join(controller_names())} (the shipped PSTO policy and its privileged-state "
        "teacher), a heuristic with parameters (apf@tuned: tuned at 0.8 m/s; apf@FILE.json; "
        "apf@'{\"spacing_radius\": 5}'), or a .pt checkpoint / .onnx file"
    )


def make_controller(name: str | Path) -> Controller:
    """A controller by name (``apf``, ``angelani``, ``janosov``, ``hover``, ``psto``, ``teacher``) or
    a policy path."""
    key = str(name)
    if is_heuristic(key):
        return make_heuristic(key)
    from psto_mj.policies.learned import LearnedPolicy

    if key.lower() == LEARNED_NAME:
        return LearnedPolicy()
    if key.lower() == TEACHER_NAME:
        policy = LearnedPolicy(shipped=TEACHER_NAME)
        policy.name = TEACHER_NAME
        return policy
    path = Path(key).expanduser()
    if path.suffix.lower() in (".pt", ".onnx") or path.exists():
        if not path.is_file():
            raise FileNotFoundError(f"policy file {path} does not exist")
        policy = LearnedPolicy(path)
        policy.name = path.stem
        return policy
    raise ValueError(
        f"unknown controller {key!r}; choose one of {', '.join(controller_names())} or give the path of a "
        ".pt checkpoint or .onnx policy"
    )


__all__ = ["Controller", "controller_help", "controller_names", "make_controller"]
