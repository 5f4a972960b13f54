"""Checkpoint files: ``checkpoint_<step>.npz`` holding the config, the network
parameters, the optimiser state and the step, written atomically (temporary
file in the same directory, fsync, rename), so a kill never leaves a partial
file under a checkpoint name. No pickle: leaves are plain arrays and the
metadata is JSON.

The sha256 covers every array and the header (config, step, meta): it finds
damage and hand edits, not forgery (anyone can write a new checksum), which is
why reading a checkpoint never imports or calls anything its header names
(``madr.training.run.load_value``). Files written before the header was
covered (no ``"covers"`` field) are checked over their arrays only.
"""
from __future__ import annotations

import hashlib
import json
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import jax
import numpy as np

from madr.files import atomic_write, atomic_write_text  # noqa: F401 (re-exported)

FORMAT_VERSION = 1
_NAME = re.compile(r"^checkpoint_(\d+)\.npz$")


def checkpoint_path(run_dir: Path, step: int) -> Path:
    return Path(run_dir) / f"checkpoint_{step:08d}.npz"


def list_checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    found = []
    for p in run_dir.iterdir():
        m = _NAME.match(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return sorted(found)


def latest_checkpoint(run_dir: Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1][1] if found else None


class CorruptCheckpoint(ValueError):
    """A checkpoint file that cannot be read or whose checksum does not match."""


def _digest(arrays: dict[str, np.ndarray], header: dict | None = None) -> str:
    """sha256 over the arrays (name, dtype, shape, bytes) and, where given, the header as canonical JSON
    (without its own ``sha256`` field)."""
    h = hashlib.sha256()
    if header is not None:
        body = json.loads(json.dumps({k: v for k, v in header.items() if k != "sha256"}))  # as read back
        h.update(json.dumps(body, sort_keys=True, separators=(",", ":")).encode())
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_checkpoint(run_dir: Path, step: int, params, opt_state, config: dict, meta: dict | None = None,
                    keep: int | None = None, extra: dict[str, np.ndarray] | None = None) -> Path:
    """Write ``checkpoint_<step>.npz``; keep only the newest ``keep`` checkpoints if given.

    ``extra`` holds named arrays that belong to the training state (e.g. the
    current MPC datasets), restored by ``read_checkpoint(...)["extra"]``.
    """
    arrays: dict[str, np.ndarray] = {f"extra.{k}": np.asarray(v) for k, v in (extra or {}).items()}
    for prefix, tree in (("params", params), ("opt", opt_state)):
        for i, leaf in enumerate(jax.tree_util.tree_leaves(tree)):
            arrays[f"{prefix}_{i:04d}"] = np.asarray(leaf)
    header = {"format": FORMAT_VERSION, "step": int(step), "config": config, "meta": meta or {},
              "covers": "arrays+header"}
    header["sha256"] = _digest(arrays, header)
    arrays["header"] = np.asarray(json.dumps(header))
    path = checkpoint_path(run_dir, step)
    atomic_write(path, lambda fh: np.savez(fh, **arrays))
    if keep is not None:
        for _, old in list_checkpoints(run_dir)[:-keep]:
            if old != path:
                old.unlink(missing_ok=True)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    """Raw contents: header (step, config, meta), the leaf lists ``params`` and ``opt``, and ``extra``.

    Raises ``CorruptCheckpoint`` for a file that cannot be read or whose sha256 (over every stored
    array; checkpoints written before madr stored it are not checked) does not match."""
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            arrays = {k: np.array(data[k]) for k in data.files if k != "header"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise CorruptCheckpoint(f"{path}: unreadable checkpoint ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not isinstance(header, dict):
        raise CorruptCheckpoint(f"{path}: the header is not a JSON object")
    if header.get("format") != FORMAT_VERSION:
        raise CorruptCheckpoint(f"{path}: checkpoint format {header.get('format')!r} not supported "
                                f"(expected {FORMAT_VERSION})")
    if "sha256" in header:
        covered = header if header.get("covers") == "arrays+header" else None
        if header["sha256"] != _digest(arrays, covered):
            raise CorruptCheckpoint(f"{path}: checksum mismatch (the file was changed or damaged)")
    step = header.get("step")
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise CorruptCheckpoint(f"{path}: the header's step is not an integer >= 0 (got {step!r})")
    for key, default in (("config", None), ("meta", {})):
        if not isinstance(header.get(key, default), dict):
            raise CorruptCheckpoint(f"{path}: the header's {key} is not a mapping")
    header.setdefault("meta", {})
    leaves = {"params": [], "opt": [], "extra": {}}
    for key in sorted(arrays):
        if key.startswith("extra."):
            leaves["extra"][key[len("extra."):]] = arrays[key]
            continue
        kind = key.split("_")[0]
        if kind not in leaves:
            raise CorruptCheckpoint(f"{path}: unexpected array {key!r}")
        leaves[kind].append(arrays[key])
    return {**header, **leaves}


def newest_good_checkpoint(run_dir: Path, warn=None) -> tuple[Path | None, dict | None]:
    """``(path, contents)`` of the newest checkpoint that reads back intact, skipping (and reporting through
    ``warn``, default ``warnings.warn``) corrupt newer ones; ``(None, None)`` if there is none."""
    for _, path in reversed(list_checkpoints(run_dir)):
        try:
            return path, read_checkpoint(path)
        except CorruptCheckpoint as exc:
            (warn or (lambda m: warnings.warn(m, stacklevel=3)))(f"skipping {exc}")
    return None, None


def remove_stale_temporaries(run_dir: Path) -> list[Path]:
    """Delete ``.*.tmp`` files an interrupted atomic write left in ``run_dir``; returns what was removed."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    stale = [p for p in run_dir.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp") and p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def restore_tree(template, leaves: list[np.ndarray], what: str):
    """Put stored leaves into the structure of ``template`` (checks count, shapes and dtypes)."""
    t_leaves, treedef = jax.tree_util.tree_flatten(template)
    if len(t_leaves) != len(leaves):
        raise ValueError(f"checkpoint {what}: {len(leaves)} arrays stored, model expects {len(t_leaves)}")
    out = []
    for i, (t, a) in enumerate(zip(t_leaves, leaves)):
        t = np.asarray(t)
        if t.shape != a.shape or t.dtype != a.dtype:
            raise ValueError(f"checkpoint {what}[{i}]: stored {a.dtype}{list(a.shape)}, model expects {t.dtype}{list(t.shape)}")
        out.append(jax.numpy.asarray(a))
    return jax.tree_util.tree_unflatten(treedef, out)
