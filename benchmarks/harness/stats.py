"""Statistics over seeds, as the benchmark tables print them.

``±`` is the sample standard deviation over seeds (``ddof=1``); the standard error of a difference of two seed
means is ``sqrt(s_a^2 / n_a + s_b^2 / n_b)``. Below two values a standard deviation or error is ``nan`` and
``fmt`` prints the mean alone.
"""
from __future__ import annotations

import math

import numpy as np


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (``nan`` for a single value)."""
    v = np.asarray(values, float)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else float("nan")


def se_mean(values, scale: float = 1.0) -> float:
    """Standard error of the mean, ``scale`` x sample standard deviation / sqrt(n) (``nan`` below 2 values)."""
    v = np.asarray(values, float)
    return float(scale * v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else float("nan")


def difference(xa, xb) -> tuple[float, float]:
    """Difference of means (a - b) and its standard error sqrt(s_a^2 / n_a + s_b^2 / n_b) (nan below 2 each)."""
    xa, xb = np.asarray(xa, float), np.asarray(xb, float)
    se = math.sqrt(xa.var(ddof=1) / xa.size + xb.var(ddof=1) / xb.size) if min(xa.size, xb.size) > 1 else float("nan")
    return float(xa.mean() - xb.mean()), se


def fmt(m: float, s: float, digits: int, scale: float = 1.0, sign: bool = False) -> str:
    """``"m ± s"`` with ``digits`` decimals, both times ``scale``; ``"m"`` alone when ``s`` is nan; ``sign``: the
    mean with its sign (``+0.5 ± 0.1``)."""
    mean = f"{scale * m:+.{digits}f}" if sign else f"{scale * m:.{digits}f}"
    if math.isnan(s):
        return mean
    return f"{mean} ± {scale * s:.{digits}f}"


def percent(m: float, s: float = float("nan"), digits: int = 2) -> str:
    """A fraction and its standard deviation in percent: ``percent(0.0726, 0.0017)`` is ``"7.26 ± 0.17%"``."""
    return f"{fmt(m, s, digits, 100.0)}%"
