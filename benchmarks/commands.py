"""Moved to ``benchmarks.harness.commands`` (``sh``, ``MADR``, ``REPO``); this module stays so that scripts and
running copies that ``from commands import sh`` (a script run as a file) or ``from benchmarks.commands import
sh`` keep working."""
from __future__ import annotations

if not __package__:  # imported as the top-level `commands` by a script run as a file
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness.commands import MADR, REPO, sh  # noqa: E402

__all__ = ["MADR", "REPO", "sh"]
