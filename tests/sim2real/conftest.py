"""Lets the sim-to-real tests import their helpers ``scenes`` and ``bless`` from this folder."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = str(Path(__file__).parent)
if HERE not in sys.path:
    sys.path.insert(0, HERE)
