"""Checkpoint files: ``checkpoint_<step>.npz`` holding the config, the network
parameters, the optimiser state and the step, written atomically (temporary
file in the same directory, fsync, rename), so a kill never leaves a partial
file under a checkpoint name. No pickle: leaves are plain arrays and the
metadata is JSON.
"""
from __future__ import annotations

import json
import re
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
    header = {"format": FORMAT_VERSION, "step": int(step), "config": config, "meta": meta or {}}
    arrays["header"] = np.asarray(json.dumps(header))
    path = checkpoint_path(run_dir, step)
    atomic_write(path, lambda fh: np.savez(fh, **arrays))
    if keep is not None:
        for _, old in list_checkpoints(run_dir)[:-keep]:
            if old != path:
                old.unlink(missing_ok=True)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    """Raw contents: header (step, config, meta), the leaf lists ``params`` and ``opt``, and ``extra``."""
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["header"]))
        if header.get("format") != FORMAT_VERSION:
            raise ValueError(f"{path}: checkpoint format {header.get('format')} not supported (expected {FORMAT_VERSION})")
        leaves = {"params": [], "opt": [], "extra": {}}
        for key in sorted(k for k in data.files if k != "header"):
            if key.startswith("extra."):
                leaves["extra"][key[len("extra."):]] = np.array(data[key])
                continue
            prefix = key.split("_")[0]
            leaves[prefix].append(np.array(data[key]))
    return {**header, **leaves}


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
