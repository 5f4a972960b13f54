"""Where the training work goes: states concentrated near the learned zero level set.

``near_boundary`` picks ``n`` of a pool of i.i.d. uniform candidates: the first
``round(uniform_share * n)`` candidates as they are (a uniform share: every region
keeps being visited), the rest without replacement with probability proportional to
``exp(-|v| / band)`` (Gumbel top-k, i.e. successive sampling by weight). ``v`` is the
current network's value at the candidates, so the work follows the network's own
boundary, not the grid's. With a pool much larger than ``n`` the kept non-uniform
states have density proportional to ``exp(-|V_theta| / band)`` times the uniform one.
Pure functions of their keys and inputs: fixed shapes, so they compile once.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def uniform_count(n: int, uniform_share: float) -> int:
    """How many of ``n`` kept states are the uniform share."""
    return int(round(uniform_share * n))


def pool_size(n: int, pool: int, uniform_share: float) -> int:
    """Candidates to draw: the uniform share plus ``pool`` candidates per weighted state."""
    k = uniform_count(n, uniform_share)
    return k + pool * (n - k)


def near_boundary(key, values, n: int, band: float, uniform_share: float):
    """Indices (n,) into a pool of ``values`` (P,): the first ``uniform_share * n`` pool entries, then
    ``n - that`` of the remaining entries drawn by weight ``exp(-|v| / band)`` without replacement."""
    k = uniform_count(n, uniform_share)
    rest = jax.lax.stop_gradient(values[k:])
    if n - k > rest.shape[0]:
        raise ValueError(f"pool of {values.shape[0]} candidates too small for {n} states")
    logits = -jnp.abs(rest) / band + jax.random.gumbel(key, rest.shape, rest.dtype)
    _, picked = jax.lax.top_k(logits, n - k)
    return jnp.concatenate([jnp.arange(k), k + picked])
