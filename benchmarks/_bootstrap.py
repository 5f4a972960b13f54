"""Lets a script run as a file import the ``benchmarks`` package.

``python benchmarks/X.py`` puts ``benchmarks/`` first on ``sys.path``, not the repository root, so ``import
benchmarks`` would fail there. A script (or ``commands.py`` / ``results_store.py`` imported by their old top-level
names) starts with::

    if not __package__:  # run as a file: make the `benchmarks` package importable
        import _bootstrap
        _bootstrap.repo_on_path()

Imported as a package module (``python -m benchmarks.X``, or ``import benchmarks.X`` from a test),
``__package__`` is ``"benchmarks"`` and nothing happens. This is the only ``sys.path`` change in ``benchmarks/``.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = str(Path(__file__).resolve().parents[1])


def repo_on_path() -> None:
    """Add the repository root to ``sys.path`` (after the script's own directory), once."""
    if ROOT not in sys.path:
        sys.path.insert(1, ROOT)
