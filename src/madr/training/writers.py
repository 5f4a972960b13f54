"""Where a run's metrics go: ``metrics.jsonl`` always, TensorBoard scalars on request.

A record is one JSON object with an integer ``step``: training records (losses, ``tau_max``, ``lr``,
``wall_s``) and events (``"event": "dataset"``, leaderboards, refinement rounds). ``metrics.jsonl`` is the
source of truth; the TensorBoard directory (``RUN/tensorboard``, ``pip install 'madr[tensorboard]'``) is a
view of it: every numeric leaf of a record becomes the scalar ``<event or train>/<key>[/<subkey>]`` at its
step. A resumed run trims ``metrics.jsonl`` to its checkpoint and rebuilds the view from what is left, so a
step is never written twice.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Iterable, Protocol

TENSORBOARD_DIR = "tensorboard"


class MetricsWriter(Protocol):
    def write(self, record: dict) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


class JsonlWriter:
    """Appends records to a JSONL file, one object a line."""

    def __init__(self, path: Path):
        self.fh = open(path, "a")

    def write(self, record: dict) -> None:
        self.fh.write(json.dumps(record) + "\n")

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


def scalars(record: dict) -> Iterable[tuple[str, float]]:
    """``(tag, value)`` for every numeric leaf of ``record`` but its step (booleans and strings are skipped)."""
    prefix = record.get("event", "train")

    def leaves(obj, path):
        if isinstance(obj, dict):
            for k, v in obj.items():
                yield from leaves(v, f"{path}/{k}")
        elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
            yield path, float(obj)

    for key, v in record.items():
        if key not in ("step", "event"):
            yield from leaves(v, f"{prefix}/{key}")


def require_tensorboard() -> None:
    """``ImportError`` (one line) where tensorboardX is not installed."""
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        raise ImportError("TensorBoard logging needs tensorboardX: pip install 'madr[tensorboard]'") from None


class TensorBoardWriter:
    """TensorBoard scalars through tensorboardX, in ``directory``."""

    def __init__(self, directory: Path):
        require_tensorboard()
        from tensorboardX import SummaryWriter

        self.tb = SummaryWriter(logdir=str(directory), flush_secs=10)

    def write(self, record: dict) -> None:
        step = record.get("step")
        if not isinstance(step, int) or isinstance(step, bool):
            return
        for tag, v in scalars(record):
            if math.isfinite(v):
                self.tb.add_scalar(tag, v, step)

    def flush(self) -> None:
        self.tb.flush()

    def close(self) -> None:
        self.tb.close()


class Writers:
    """Fan-out to several writers; the one object a run loop writes through."""

    def __init__(self, writers: list):
        self.writers = writers

    def write(self, record: dict) -> None:
        for w in self.writers:
            w.write(record)

    def flush(self) -> None:
        for w in self.writers:
            w.flush()

    def close(self) -> None:
        for w in self.writers:
            w.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_records(path: Path) -> list[dict]:
    """The records of a JSONL file (lines that are not JSON objects are skipped)."""
    out = []
    if path.exists():
        for line in path.read_text(errors="replace").splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict):
                out.append(rec)
    return out


def open_writers(run_dir: Path, metrics_path: Path, tensorboard: bool) -> Writers:
    """The run's writers. With ``tensorboard``, ``run_dir/tensorboard`` is rebuilt from ``metrics_path``'s
    records first (a resumed run's trimmed history), then written alongside it."""
    writers: list = []
    if tensorboard:
        directory = run_dir / TENSORBOARD_DIR
        shutil.rmtree(directory, ignore_errors=True)  # a view: rebuilt whole (a kill mid-rebuild is rebuilt again)
        tb = TensorBoardWriter(directory)
        for rec in read_records(metrics_path):
            tb.write(rec)
        writers.append(tb)
    writers.insert(0, JsonlWriter(metrics_path))
    return Writers(writers)
