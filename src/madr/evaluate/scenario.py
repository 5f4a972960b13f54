"""Scenario-optimisation bound with discarded constraints, exact (no scipy).

``binomial_cdf(k, n, p) = P(Bin(n, p) <= k) = sum_{i <= k} C(n, i) p^i (1 - p)^(n - i)``
equals the regularised incomplete beta ``I_{1-p}(n - k, k + 1)``. The scenario
bound for a one-dimensional decision (the level ``delta``) with ``k`` of ``n``
i.i.d. samples violating (Campi & Garatti 2008; Lin & Bansal 2023):

    P^n{ violation probability > epsilon } <= binomial_cdf(k, n, epsilon),

so ``epsilon(n, k, beta) = 1 - BetaInv(beta; n - k, k + 1)`` is the ``p``
solving ``binomial_cdf(k, n, p) = beta``. The tail is summed in log space
(``lgamma`` terms, ``logsumexp``) and ``epsilon`` found by bisection on ``p``,
returning the upper end of the final bracket, so it never understates.
"""
from __future__ import annotations

import math

import numpy as np


def _check(k: int, n: int):
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (isinstance(k, (int, np.integer)) and 0 <= k <= n):
        raise ValueError(f"k must be an integer in [0, n={n}], got {k!r}")


def log_binomial_cdf(k: int, n: int, p: float) -> float:
    """log P(Bin(n, p) <= k), exact up to float64 rounding of the log terms."""
    _check(k, n)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must be in [0, 1], got {p}")
    if k == n or p == 0.0:
        return 0.0
    if p == 1.0:
        return -math.inf
    i = np.arange(k + 1, dtype=np.float64)
    j = i[1:]
    log_c = np.concatenate([[0.0], np.cumsum(np.log(n - j + 1) - np.log(j))])  # log C(n, i), by the ratio recurrence
    terms = log_c + i * math.log(p) + (n - i) * math.log1p(-p)
    top = terms.max()
    return float(top + math.log(np.exp(terms - top).sum()))


def binomial_cdf(k: int, n: int, p: float) -> float:
    return math.exp(log_binomial_cdf(k, n, p))


def scenario_epsilon(n: int, k: int, beta: float, tol: float = 1e-12) -> float:
    """Smallest epsilon with ``binomial_cdf(k, n, epsilon) <= beta`` (= 1 - BetaInv(beta; n - k, k + 1)).

    With ``k`` violations among ``n`` i.i.d. samples, the true violation
    probability is at most epsilon with confidence ``1 - beta``.
    """
    _check(k, n)
    if not 0.0 < beta < 1.0:
        raise ValueError(f"beta must be in (0, 1), got {beta}")
    if k == n:
        return 1.0
    log_beta = math.log(beta)
    if k == 0:  # closed form: (1 - eps)^n = beta
        return -math.expm1(log_beta / n)
    lo, hi = 0.0, 1.0  # cdf(lo) > beta >= cdf(hi); the cdf falls as p grows
    while hi - lo > tol * max(hi, 1e-300) and hi - lo > 1e-300:
        mid = 0.5 * (lo + hi)
        if log_binomial_cdf(k, n, mid) > log_beta:
            lo = mid
        else:
            hi = mid
    return hi


def max_violations(n: int, epsilon: float, beta: float) -> int:
    """Largest k with ``scenario_epsilon(n, k, beta) <= epsilon``; -1 if none (n too small)."""
    if scenario_epsilon(n, 0, beta) > epsilon:
        return -1
    lo, hi = 0, n  # eps(lo) <= epsilon; find the last such k (eps grows with k)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if scenario_epsilon(n, mid, beta, tol=1e-9) <= epsilon:
            lo = mid
        else:
            hi = mid - 1
    return lo


def min_samples(epsilon: float, beta: float) -> int:
    """Fewest samples for any certificate at (epsilon, beta): k = 0 needs (1 - epsilon)^n <= beta."""
    check_levels(epsilon, beta)
    n = math.ceil(math.log(beta) / math.log1p(-epsilon))
    while scenario_epsilon(n, 0, beta) > epsilon:  # guard against rounding at the ceiling
        n += 1
    return n


def check_levels(epsilon: float, beta: float):
    if not 0.0 < epsilon < 1.0:
        raise ValueError(f"epsilon must be in (0, 1), got {epsilon}")
    if not 0.0 < beta < 1.0:
        raise ValueError(f"beta must be in (0, 1), got {beta}")
