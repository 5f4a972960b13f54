"""Soft actor-critic parts: ReLU MLPs, the tanh-squashed Gaussian, and the map
from the squashed cube ``(-1, 1)^m`` onto an input set.

Actions live in cube coordinates ``y = tanh(z)``, ``z ~ N(mu, sigma^2)``
per dimension; entropies and log-probabilities are those of ``y`` (the
set map below is fixed, so it only shifts them). A ``Box`` is reached by
the affine map ``center + half_width * y``; a ``Ball`` by the radial map
``center + radius * y * |y|_inf / |y|_2``, a bijection of the cube onto it.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from madr.sets import Ball, Box, InputSet

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_LOG_2PI = math.log(2.0 * math.pi)


def mlp_init(key, sizes, dtype=jnp.float32):
    """``[(W, b), ...]`` with Glorot-uniform weights and zero biases; ``W`` of shape (n_in, n_out)."""
    params = []
    for k, (n_in, n_out) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
        bound = math.sqrt(6.0 / (n_in + n_out))
        params.append((jax.random.uniform(k, (n_in, n_out), dtype, -bound, bound), jnp.zeros((n_out,), dtype)))
    return params


def mlp_apply(params, h):
    """ReLU hidden layers, linear output; ``h`` of shape (..., n_in)."""
    for W, b in params[:-1]:
        h = jax.nn.relu(h @ W + b)
    W, b = params[-1]
    return h @ W + b


def gaussian_head(out):
    """Split an actor's output (..., 2m) into ``mu`` and ``log_std`` (smoothly bounded to [-5, 2])."""
    mu, raw = jnp.split(out, 2, axis=-1)
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(raw) + 1.0)
    return mu, log_std


def tanh_gaussian_log_prob(z, mu, log_std):
    """log density of ``y = tanh(z)`` at the pre-image ``z``, summed over the last axis.

    ``log p(y) = log N(z; mu, sigma) - sum log(1 - tanh(z)^2)``, the Jacobian term
    written as ``2 (log 2 - z - softplus(-2 z))`` to stay finite where ``|y| -> 1``.
    """
    normal = -0.5 * (((z - mu) / jnp.exp(log_std)) ** 2 + _LOG_2PI) - log_std
    log_det = 2.0 * (math.log(2.0) - z - jax.nn.softplus(-2.0 * z))
    return jnp.sum(normal - log_det, axis=-1)


def sample_tanh_gaussian(key, mu, log_std):
    """Reparameterised draw: returns ``y = tanh(mu + sigma eps)`` and ``log p(y)``."""
    z = mu + jnp.exp(log_std) * jax.random.normal(key, mu.shape, mu.dtype)
    return jnp.tanh(z), tanh_gaussian_log_prob(z, mu, log_std)


def cube_to_set(s: InputSet, y):
    """Map cube coordinates ``y`` (..., m) in [-1, 1]^m onto the input set ``s``."""
    if isinstance(s, Box):
        return jnp.asarray(s.center, y.dtype) + jnp.asarray(s.half_width, y.dtype) * y
    if isinstance(s, Ball):
        n2 = jnp.linalg.norm(y, axis=-1, keepdims=True)
        ninf = jnp.max(jnp.abs(y), axis=-1, keepdims=True)
        scale = jnp.where(n2 > 1e-12, ninf / jnp.maximum(n2, 1e-12), 1.0)
        return jnp.asarray(s.center, y.dtype) + s.radius * y * scale
    raise TypeError(f"unsupported input set {s!r} (Box or Ball)")
