"""Output files: atomic writes (a kill or a full disk never leaves a partial file under the final name),
modes from the umask, and JSON without non-finite numbers."""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_WRITING: set[str] = set()  # temporary files being written now (see remove_pending_temporaries)


def remove_pending_temporaries() -> None:
    """Delete the temporary files of writes still in progress (for a signal handler that ends the process
    without unwinding: what ``atomic_write`` would have cleaned up on its way out)."""
    for tmp in list(_WRITING):
        try:
            os.unlink(tmp)
        except OSError:
            pass


def atomic_write(path: Path, write) -> None:
    """Call ``write(fh)`` on a temporary file beside ``path``, fsync, then rename it to ``path``.

    The file gets the mode an ordinary ``open`` would give (0666 less the umask); on any failure (a full
    disk, a signal) the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    _WRITING.add(tmp)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    finally:
        _WRITING.discard(tmp)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda fh: fh.write(text.encode()))


def finite_json(obj):
    """``obj`` with every non-finite float replaced by ``None`` (JSON has no NaN or inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    return obj


def json_text(obj, indent: int | None = 2) -> str:
    """Strict JSON (non-finite numbers as ``null``), ending with a newline."""
    return json.dumps(finite_json(obj), indent=indent, allow_nan=False) + "\n"


def write_json(path: Path, obj) -> Path:
    atomic_write_text(path, json_text(obj))
    return Path(path)


def save_figure(fig, path: Path, **kwargs) -> Path:
    """``fig.savefig`` through ``atomic_write`` (the format from the suffix)."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    atomic_write(path, lambda fh: fig.savefig(fh, **kwargs))
    return path
