"""Pursuer controllers: heuristics and learned policies, by name or path."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from psto_mj.policies.base import RUNTIMES, Controller, check_runtime
from psto_mj.policies.heuristics import HEURISTICS, is_heuristic, make_heuristic

LEARNED_NAME = "psto"
TEACHER_NAME = "teacher"
"""The shipped privileged-state teacher (acts on exact states of every entity)."""
ONBOARD_TEACHER_NAME = "teacher-onboard"
"""The shipped teacher fed the evader and teammates as the pursuers estimate them."""
SOLO_NAME = "psto-1v1"
"""The paper's 1-vs-1 ablation: the shipped PSTO policy flying alone against the evader."""
FULL_SPEED_SUFFIX = "+full"
"""``NAME+full`` / ``PATH+full``: a learned controller with every command at the speed limit, in
the direction it chooses (``LearnedPolicy.full_speed``)."""
MEAN_SPEED_SUFFIX = "+mean"
"""``NAME+mean`` / ``PATH+mean``: a learned controller flying the actor's mean command as it is,
whatever its policy file says (the shipped student's says full speed)."""
SPEED_SUFFIXES = {FULL_SPEED_SUFFIX: True, MEAN_SPEED_SUFFIX: False}
REFLECTED_SUFFIX = "+sym"
"""``NAME+sym`` / ``PATH+sym`` (after any speed suffix: ``PATH+full+sym``): a PSTO policy
averaged with its left-right reflection (:attr:`LearnedPolicy.symmetric
<psto_mj.policies.learned.LearnedPolicy.symmetric>`)."""
PLAIN_SUFFIX = "+plain"
"""``NAME+plain`` / ``PATH+plain``: a PSTO policy's network alone, whatever its policy file says
(the shipped student's says symmetric: ``psto+plain`` is its network without the reflection)."""
REFLECTION_SUFFIXES = {REFLECTED_SUFFIX: True, PLAIN_SUFFIX: False}
ENSEMBLE_SEPARATOR = "&"
"""``A&B`` (``'psto+sym&PATH+full+sym'``): PSTO policies averaged, each with its own suffixes
(:class:`psto_mj.policies.ensemble.Averaged`)."""
FULL_SPEED_NAME = "psto-full"
"""The shipped PSTO policy at the speed limit (``psto+full``; the shipped student flies so anyway)."""
SOLO_TASK = {"num_pursuers": 1}
"""What the 1-vs-1 ablation changes in any task it is evaluated in."""
BASELINE_NAMES = ("reactive", "velocity", "separated", "open")
"""The paper's learned baselines, shipped trained: Purely Reactive, Velocity-Aware,
Separated-Input and OPEN (:mod:`psto_mj.policies.baselines`)."""


def _ending(key: str, suffixes: Iterable[str]) -> str:
    """The one of ``suffixes`` that ``key`` ends in (any case), or ``""``."""
    return next((x for x in suffixes if key.lower().endswith(x)), "")


def split_speed_suffix(key: str) -> tuple[str, str]:
    """``("PATH", "+full")`` for ``PATH+full`` (likewise ``+mean``, ``+sym``, ``+plain`` and
    ``+full+sym``), ``(key, "")`` without a suffix."""
    base, suffix = key, ""
    while tail := _ending(base, (*SPEED_SUFFIXES, *REFLECTION_SUFFIXES)):
        base, suffix = base[: len(base) - len(tail)], base[len(base) - len(tail) :] + suffix
    return base, suffix.lower()


def last_suffix(key: str, suffixes: dict[str, bool]) -> tuple[str, str]:
    """``(base, suffix)`` for ``key`` ending in one of ``suffixes`` (any case), ``(key, "")``
    without one. Two of the same kind in a row (``psto+plain+sym``, ``PATH+full+mean``) contradict
    or repeat each other and are refused."""
    suffix = _ending(key, suffixes)
    base = key[: len(key) - len(suffix)]
    if suffix and (before := _ending(base, suffixes)):
        raise ValueError(
            f"{key}: {before} and {suffix} set the same thing; give one of {', '.join(suffixes)}"
        )
    return base, suffix


def controller_names() -> list[str]:
    """Names :func:`make_controller` accepts besides file paths."""
    return [
        *sorted(HEURISTICS), LEARNED_NAME, FULL_SPEED_NAME, SOLO_NAME, *BASELINE_NAMES, TEACHER_NAME,
        ONBOARD_TEACHER_NAME,
    ]  # fmt: skip


def controller_help() -> str:
    """One line for ``--controller`` flags."""
    return (
        f"controller: {', '.join(controller_names())} (the shipped PSTO policy, the same policy at "
        "the speed limit, the same policy flying alone, the Purely Reactive, Velocity-Aware, "
        "Separated-Input and OPEN baselines, the "
        "privileged-state teacher and the teacher on the pursuers' estimates), a heuristic with "
        "parameters (apf@tuned: tuned at 0.8 m/s; apf@FILE.json; "
        "apf@'{\"spacing_radius\": 5}'), or a .pt checkpoint / .onnx file; a learned one with "
        "+full (teacher+full, PATH+full) flies every command at the speed limit, with +mean (psto+mean) "
        "the actor's mean command as it is; a PSTO policy with +sym (PATH+full+sym) is "
        "averaged with its left-right reflection, as the shipped psto is, and with +plain "
        "(psto+plain) is its network alone; A&B (quoted) averages PSTO policies A and B"
    )


def make_controller(name: str | Path, runtime: str = "torch") -> Controller:
    """A controller by name (``apf``, ``angelani``, ``janosov``, ``hover``, ``psto``, ``psto-full``,
    ``psto-1v1``, ``reactive``, ``velocity``, ``separated``, ``open``, ``teacher``, ``teacher-onboard``) or a
    policy path.

    A controller that needs a task of its own carries it as ``task_overrides`` (TaskConfig
    overrides): ``psto-1v1`` has :data:`SOLO_TASK`, one pursuer whatever the team size asked for.
    ``runtime`` (:data:`~psto_mj.policies.base.RUNTIMES`): what a learned controller acts through,
    torch or ONNX Runtime (``LearnedPolicy(runtime=...)``); heuristics ignore it.
    """
    check_runtime(runtime)  # heuristics never reach LearnedPolicy's own check
    if ENSEMBLE_SEPARATOR in str(name):
        from psto_mj.policies.ensemble import Averaged

        parts = [p.strip() for p in str(name).split(ENSEMBLE_SEPARATOR)]
        if not all(parts):
            sep = ENSEMBLE_SEPARATOR
            raise ValueError(f"{name}: an ensemble is A{sep}B[{sep}...], with no empty part")
        return Averaged([make_controller(p, runtime) for p in parts])
    key = str(name)
    # One suffix at a time, the last first: PATH+full+sym reflects PATH+full.
    base, suffix = last_suffix(key, REFLECTION_SUFFIXES)
    if suffix:
        return _reflection(base, suffix, runtime)
    base, suffix = last_suffix(key, SPEED_SUFFIXES)
    if suffix:
        if last := _ending(base, REFLECTION_SUFFIXES):
            inner = base[: -len(last)]
            raise ValueError(f"{key}: put {last} last ({inner}{suffix}{last})")
        return _at_speed(base, suffix, SPEED_SUFFIXES[suffix], runtime)
    if is_heuristic(key):
        return make_heuristic(key)
    from psto_mj.policies.learned import LearnedPolicy

    if key.lower() == LEARNED_NAME:
        return LearnedPolicy(runtime=runtime)
    if key.lower() == FULL_SPEED_NAME:
        policy = _at_speed(LEARNED_NAME, FULL_SPEED_SUFFIX, True, runtime)
        policy.name = FULL_SPEED_NAME
        return policy
    if key.lower() == SOLO_NAME:
        policy = LearnedPolicy(runtime=runtime)
        policy.name = SOLO_NAME
        policy.task_overrides = {**policy.task_overrides, **SOLO_TASK}
        return policy
    if key.lower() in BASELINE_NAMES:
        policy = LearnedPolicy(shipped=key.lower(), runtime=runtime)
        policy.name = key.lower()
        return policy
    if key.lower() in (TEACHER_NAME, ONBOARD_TEACHER_NAME):
        policy = LearnedPolicy(shipped=TEACHER_NAME, runtime=runtime)
        policy.name = TEACHER_NAME
        if key.lower() == ONBOARD_TEACHER_NAME:
            from psto_mj.policies.teacher import OnboardTeacher

            return OnboardTeacher(policy)
        return policy
    path = Path(key).expanduser()
    if path.suffix.lower() in (".pt", ".onnx") or path.exists():
        if not path.is_file():
            raise FileNotFoundError(f"policy file {path} does not exist")
        policy = LearnedPolicy(path, runtime=runtime)
        policy.name = path.stem
        return policy
    raise ValueError(
        f"unknown controller {key!r}; choose one of {', '.join(controller_names())} or give the path of a "
        ".pt checkpoint or .onnx policy"
    )


def _at_speed(key: str, suffix: str, full: bool, runtime: str) -> Controller:
    """The learned controller ``key`` flying every command at the speed limit (``full``) or its
    mean command as it is."""
    from psto_mj.policies.learned import LearnedPolicy

    policy = make_controller(key, runtime)
    if not isinstance(policy, LearnedPolicy):
        raise ValueError(
            f"{key}{suffix}: {suffix} applies to a learned policy (psto, teacher, the "
            f"baselines or a .pt / .onnx file), not to {key!r}"
        )
    policy.full_speed = full
    policy.name += suffix
    return policy


def _reflection(key: str, suffix: str, runtime: str) -> Controller:
    """The PSTO policy ``key`` averaged with its left-right reflection (``+sym``) or alone
    (``+plain``)."""
    from psto_mj.policies.learned import LearnedPolicy

    policy = make_controller(key, runtime)
    if not isinstance(policy, LearnedPolicy):
        raise ValueError(
            f"{key}{suffix}: {suffix} applies to a PSTO policy (psto or a .pt / .onnx file of one), "
            f"not to {key!r}"
        )
    policy.symmetric = REFLECTION_SUFFIXES[suffix]
    policy.name += suffix
    return policy


__all__ = [
    "BASELINE_NAMES",
    "ENSEMBLE_SEPARATOR",
    "RUNTIMES",
    "Controller",
    "controller_help",
    "controller_names",
    "last_suffix",
    "make_controller",
    "split_speed_suffix",
]
