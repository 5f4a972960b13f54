"""Moved to ``benchmarks.harness.records`` (``store``); this module stays so that scripts and running copies that
``from results_store import store`` (a script run as a file) or ``from benchmarks.results_store import store``
keep working."""
from __future__ import annotations

if not __package__:  # imported as the top-level `results_store` by a script run as a file
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness.records import store  # noqa: E402

__all__ = ["store"]
