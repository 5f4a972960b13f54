"""Sine network (SIREN layout, as in DeepReach).

``depth`` hidden layers of ``width`` x ``width`` follow an input layer, so the
default (width 512, depth 3) has four sine layers and a linear head:
``h0 = sin(omega0 (W0 z + b0))``, ``h_k = sin(omega0 (W_k h_{k-1} + b_k))``,
``out = W_head h + b_head``.

Initialisation (DeepReach): first-layer weights U(+-1/n_in), all other weights
U(+-sqrt(6/n_in)/omega0); biases U(+-1/sqrt(n_in)) (PyTorch's Linear default).
Parameters are a list of ``(W, b)`` pairs, ``W`` of shape (n_in, n_out).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from madr.value.sine import sine


@dataclass(frozen=True)
class SineNetwork:
    in_dim: int
    width: int = 512
    depth: int = 3
    omega0: float = 30.0
    sine_impl: str = "auto"

    def init(self, key, dtype=jnp.float32):
        sizes = [self.in_dim] + [self.width] * (self.depth + 1) + [1]
        params = []
        keys = jax.random.split(key, len(sizes) - 1)
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            kw, kb = jax.random.split(keys[i])
            bound = 1.0 / n_in if i == 0 else (6.0 / n_in) ** 0.5 / self.omega0
            W = jax.random.uniform(kw, (n_in, n_out), dtype, -bound, bound)
            b_bound = 1.0 / n_in**0.5
            b = jax.random.uniform(kb, (n_out,), dtype, -b_bound, b_bound)
            params.append((W, b))
        return params

    def apply(self, params, z):
        """Network output for input ``z`` of shape (..., in_dim); returns shape (...,)."""
        h = z
        for W, b in params[:-1]:
            h = sine(self.omega0 * (h @ W + b), self.sine_impl)
        W, b = params[-1]
        return (h @ W + b)[..., 0]


def parameter_count(params) -> int:
    return int(sum(x.size for x in jax.tree_util.tree_leaves(params)))
