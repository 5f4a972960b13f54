"""Two batching helpers used across evaluation: chunked evaluation and rejection sampling.

* ``map_chunks(fn, xs, chunk)``: ``fn`` compiled once on fixed-size chunks of
  the leading axis (the last chunk padded by repeating its final row), results
  concatenated and cut back to ``len(xs)``.
* ``rejection_sample(draw, accept, n)``: draw candidate batches until ``n``
  accepted rows exist; returns them in draw order and the accepted share of
  all candidates drawn (an unbiased estimate of the accepted volume fraction
  when ``draw`` is uniform).
"""
from __future__ import annotations

from typing import Callable

import jax
import numpy as np


def map_chunks(fn: Callable, xs, chunk: int = 32768, jit: bool = True,
               progress: Callable[[int], object] | None = None) -> np.ndarray:
    """``np.concatenate([fn(c) for c in chunks(xs)])`` with one compiled shape (padded last chunk);
    ``progress(rows)`` is called after each chunk with its number of real rows (e.g. a tqdm ``update``)."""
    f = jax.jit(fn) if jit else fn
    xs = np.asarray(xs)
    n = len(xs)
    if n == 0:
        raise ValueError("map_chunks needs at least one row")
    chunk = min(chunk, n)
    pad = (-n) % chunk
    if pad:
        xs = np.concatenate([xs, np.repeat(xs[-1:], pad, axis=0)])
    out = []
    for i in range(0, len(xs), chunk):
        out.append(np.asarray(f(xs[i:i + chunk])))
        if progress is not None:
            progress(min(chunk, n - i))
    return np.concatenate(out)[:n]


def rejection_sample(draw: Callable[[int], np.ndarray], accept: Callable[[np.ndarray], np.ndarray], n: int,
                     max_rounds: int = 200, what: str = "states") -> tuple[np.ndarray, float]:
    """``n`` rows of ``draw(r)`` (round ``r``'s candidate batch) for which ``accept`` is true.

    Returns ``(rows[:n], accepted / drawn)``; raises ``RuntimeError`` naming ``what`` after ``max_rounds``.
    """
    found, total, drawn = [], 0, 0
    for r in range(max_rounds):
        cand = np.asarray(draw(r))
        ok = np.asarray(accept(cand), bool)
        found.append(cand[ok])
        total += int(ok.sum())
        drawn += len(cand)
        if total >= n:
            return np.concatenate(found)[:n], total / drawn
    raise RuntimeError(f"found only {total} of {n} {what} in {drawn:,} candidates")
