"""A benchmark's results file: a JSON list of records, one per (identity) key, updated under a lock.

Several benchmark processes may write the same file; each update is read, replace, atomic rename.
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
