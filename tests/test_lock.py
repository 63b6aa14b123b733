"""The guard: the installed packages are the ones requirements.lock pins.

A green suite on a machine whose packages drifted from the lock proves nothing about a fresh
install, so this fails and names every package that differs. ``PSTO_UNLOCKED=1`` (set by
``scripts/test.sh --latest``) is the deliberate exception.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.utils import canonicalize_name
from packaging.version import Version

LOCK = Path(__file__).resolve().parents[1] / "requirements.lock"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)\s*(?:;\s*(.+))?$")


def locked() -> dict[str, str]:
    """{canonical name: version} of the lock's pins whose environment marker holds here."""
    pins = {}
    for line in LOCK.read_text().splitlines():
        match = PIN.match(line.strip())
        if match and (match.group(3) is None or Marker(match.group(3)).evaluate()):
            pins[canonicalize_name(match.group(1))] = match.group(2)
    return pins


def installed() -> dict[str, str]:
    return {canonicalize_name(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()}


def test_the_lock_pins_the_libraries_the_code_calls():
    pins = locked()
    for name in ("rsl-rl-lib", "mujoco", "dm-control", "torch", "numpy", "rerun-sdk", "rosbags", "pytest"):
        assert name in pins, f"requirements.lock does not pin {name}"
    assert Version(pins["rsl-rl-lib"]).major == 6
    assert pins["torch"].endswith("+cpu"), "the lock must pin torch's CPU wheel"


@pytest.mark.skipif(os.environ.get("PSTO_UNLOCKED") == "1", reason="PSTO_UNLOCKED=1: newest releases")
def test_installed_packages_are_the_locked_ones():
    have = installed()
    drift = [
        f"{name} {have.get(name, 'not installed')} (lock: {version})"
        for name, version in sorted(locked().items())
        if name != "setuptools" and have.get(name) != version  # setuptools: the venv's own
    ]
    assert not drift, (
        "installed packages differ from requirements.lock: "
        + "; ".join(drift)
        + ". Run bash scripts/setup.sh (installs the lock) or regenerate it with bash scripts/lock.sh"
    )
