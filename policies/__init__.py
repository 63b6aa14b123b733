"""Pursuer controllers: heuristics and learned policies, by name or path."""

from __future__ import annotations

from psto_mj.policies.base import Controller
from psto_mj.policies.heuristics import HEURISTICS


def controller_names() -> list[str]:
    """Names :func:`make_controller` accepts besides file paths."""
    return sorted(HEURISTICS)


def controller_help() -> str:
    """One line for ``--controller`` flags."""
    return "controller: " + ", ".join(controller_names())


def make_controller(name: str) -> Controller:
    """A controller by name (``apf``, ``angelani``, ``janosov``, ``hover``)."""
    key = str(name).lower()
    if key in HEURISTICS:
        return HEURISTICS[key]()
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(controller_names())}")


__all__ = ["Controller", "controller_names", "make_controller"]
