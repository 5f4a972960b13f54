"""A result's figure, drawn after the result is written: a figure that fails loses nothing."""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable


def try_figure(make: Callable[..., Path], *args, warn: Callable[[str], None] | None = None, **kwargs) -> Path | None:
    """``make(*args, **kwargs)`` (the figure's path), or None after one line to ``warn`` (default
    ``warnings.warn``) saying why it could not be drawn or written."""
    try:
        return make(*args, **kwargs)
    except (OSError, ValueError, RuntimeError) as exc:
        first = (str(exc).splitlines() or [""])[0]
        (warn or warnings.warn)(f"figure not written ({type(exc).__name__}: {first[:160]})")
        return None
