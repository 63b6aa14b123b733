"""Errors for policy files, and the one that names an installed library that does not fit.

A checkpoint whose weights do not fit its recorded architecture is the file's fault
(:class:`PolicyLoadError`); a library whose classes or signatures changed under this code is
the environment's (:class:`LibraryMismatchError`): its message names the installed version,
the tested one and the fix, instead of blaming the file.
"""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

LOCK_FILE = Path(__file__).resolve().parents[1] / "requirements.lock"
"""The tested package set, beside the sources in a checkout (absent from a wheel install)."""


class PolicyLoadError(ValueError):
    """A file is not a usable psto_mj policy (wrong format, architecture or corrupt)."""


class LibraryMismatchError(PolicyLoadError):
    """An installed library does not provide what this code calls (another major version?)."""


def installed_version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def tested_version(package: str) -> str:
    """The version in requirements.lock when it is there, else the range psto_mj requires."""
    name = re.escape(package)
    if LOCK_FILE.is_file():
        match = re.search(rf"^{name}==(\S+)", LOCK_FILE.read_text(), flags=re.MULTILINE | re.IGNORECASE)
        if match:
            return match.group(1)
    for req in importlib.metadata.requires("psto_mj") or []:
        match = re.match(rf"{name}\s*([<>=!~][^;]*)", req, flags=re.IGNORECASE)
        if match:
            return match.group(1).strip()
    return "unknown"


def raised_in(err: BaseException, module: str) -> bool:
    """Whether ``err`` was raised in code of the top-level package ``module`` (its innermost frame:
    a call with a signature the library no longer has fails in the library's calling frame)."""
    tb = err.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    return tb.tb_frame.f_globals.get("__name__", "").split(".")[0] == module


def library_mismatch(package: str, err: BaseException) -> LibraryMismatchError:
    """The error for ``err`` raised inside ``package`` because its API is not the tested one."""
    first = str(err).splitlines()[0] if str(err) else type(err).__name__
    return LibraryMismatchError(
        f"the installed {package} {installed_version(package) or '(not installed)'} does not fit this "
        f"psto_mj, tested with {package} {tested_version(package)} ({type(err).__name__}: {first}). "
        "Fix: bash scripts/setup.sh installs the tested set (requirements.lock); outside a checkout, "
        f"pip install '{package}=={tested_version(package)}'"
    )
