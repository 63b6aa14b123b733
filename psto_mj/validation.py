"""The one family of configuration checks, with one error format.

Every typed config validates itself in ``__post_init__`` with these, so every bad value reads
the same way: ``"<Owner>.<field> must be <requirement>, got <value>"``, raised as
:class:`ConfigError` (a ``ValueError``, so callers that catch ``ValueError`` keep working).
Command lines map the ``<field>`` back to their flag (:func:`psto_mj.cli.flag_error`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from numbers import Integral, Real
from typing import Any, NoReturn

__all__ = [
    "ConfigError",
    "check_bool",
    "check_choice",
    "check_int",
    "check_interval",
    "check_positive",
    "check_real",
    "check_vector",
    "fail",
]


class ConfigError(ValueError):
    """A configuration value outside what it may be."""


def fail(owner: str, name: str, requirement: str, value: Any) -> NoReturn:
    raise ConfigError(f"{owner}.{name} must be {requirement}, got {value!r}")


def _is_int(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    left = "(" if lo_open or math.isinf(lo) else "["
    right = ")" if hi_open or math.isinf(hi) else "]"
    return f"{left}{lo:g}, {hi:g}{right}"


def check_int(owner: str, name: str, value: Any, lo: int | None = None, hi: int | None = None) -> None:
    """An integer (not a bool) with ``lo <= value <= hi`` where given."""
    if _is_int(value) and (lo is None or value >= lo) and (hi is None or value <= hi):
        return
    if lo is not None and hi is not None:
        fail(owner, name, f"an integer in [{lo}, {hi}]", value)
    fail(owner, name, f"an integer >= {lo}" if lo is not None else "an integer", value)


def check_real(
    owner: str,
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """A finite real number in the interval from ``lo`` to ``hi`` (open or closed at each end)."""
    if (
        _is_real(value)
        and (value > lo if lo_open else value >= lo)
        and (value < hi if hi_open else value <= hi)
    ):
        return
    if math.isinf(lo) and math.isinf(hi):
        fail(owner, name, "a finite number", value)
    fail(owner, name, f"a number in {_interval(lo, hi, lo_open, hi_open)}", value)


def check_positive(owner: str, *pairs: tuple[str, Any]) -> None:
    """Each ``(name, value)`` a finite number > 0."""
    for name, value in pairs:
        if not (_is_real(value) and value > 0):
            fail(owner, name, "a finite number > 0", value)


def check_bool(owner: str, name: str, value: Any) -> None:
    if not isinstance(value, bool):
        fail(owner, name, "true or false", value)


def check_choice(owner: str, name: str, value: Any, choices: Collection[Any]) -> None:
    if value not in choices:
        fail(owner, name, " or ".join(repr(c) for c in choices), value)


def check_interval(owner: str, name: str, value: Any, lo: float = 0.0, hi: float = math.inf) -> None:
    """A pair ``(low, high)`` of finite numbers with ``lo <= low <= high <= hi``."""
    ok = isinstance(value, Sequence) and len(value) == 2 and all(_is_real(v) for v in value)
    if not (ok and lo <= value[0] <= value[1] <= hi):
        bound = f" <= {hi:g}" if math.isfinite(hi) else ""
        fail(owner, name, f"an interval (low, high) with {lo:g} <= low <= high{bound}", value)


def check_vector(
    owner: str, name: str, value: Any, length: int, positive: bool = False, nonnegative: bool = False
) -> None:
    """A sequence of ``length`` finite numbers (each > 0 if ``positive``, >= 0 if ``nonnegative``)."""
    ok = isinstance(value, Sequence) and len(value) == length and all(_is_real(v) for v in value)
    if ok and positive:
        ok = min(value) > 0
    if ok and nonnegative:
        ok = min(value) >= 0
    if not ok:
        what = "positive numbers" if positive else "numbers >= 0" if nonnegative else "finite numbers"
        fail(owner, name, f"{length} {what}", value)
