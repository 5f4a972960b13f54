"""A benchmark's results file: a JSON list of records.

``store`` updates one record, keyed by its identity fields, under a lock: several benchmark processes may write
the same file; each update is read, replace, atomic rename (``benchmarks/results/*.json``). ``load_results`` /
``save_results`` read and rewrite a whole file (``benchmarks/frontier/results.json``,
``benchmarks/quad_seeds/results.json``: one sweep process at a time).
"""
from __future__ import annotations

import fcntl
import json
from pathlib import Path


def store(path: Path, rec: dict, identity: tuple[str, ...]) -> None:
    """Add ``rec`` to the records in ``path``, replacing one that agrees with it on every ``identity`` key."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        records = json.loads(path.read_text()) if path.exists() else []
        records = [r for r in records if not all(r.get(k) == rec.get(k) for k in identity)] + [rec]
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(records, indent=2) + "\n")
        tmp.replace(path)


def load_results(path: Path) -> list[dict]:
    """The records in ``path``; none if it does not exist."""
    return json.loads(path.read_text()) if path.exists() else []


def save_results(path: Path, records: list[dict]) -> None:
    """Write ``records`` to ``path`` (one-space indent), atomically."""
    from madr.files import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(records, indent=1) + "\n")
