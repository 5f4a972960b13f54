"""Compact input sets.

Each set answers the one question the Hamiltonian needs,
``extreme_point(direction) = argmax_{a in set} direction . a``, and offers
``sample`` (uniform) and ``clip`` (projection onto the set). All methods are
vectorised over leading batch dimensions of their array arguments.

Ties (a zero direction component for a box, a zero direction for a ball) go to
the upper bound for boxes and to the centre for balls.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


def _as_vector(name: str, value) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _freeze(obj, **fields) -> None:
    """Set the fields of a frozen dataclass from its own ``__init__`` (after validation)."""
    for name, value in fields.items():
        object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box ``{a : lo <= a <= hi}``."""

    lo: np.ndarray
    hi: np.ndarray

    def __init__(self, lo, hi):
        lo_arr, hi_arr = _as_vector("lo", lo), _as_vector("hi", hi)
        if lo_arr.shape == (1,) and hi_arr.shape != (1,):
            lo_arr = np.full_like(hi_arr, lo_arr[0])
        if hi_arr.shape == (1,) and lo_arr.shape != (1,):
            hi_arr = np.full_like(lo_arr, hi_arr[0])
        if lo_arr.shape != hi_arr.shape:
            raise ValueError(f"Box lo and hi must have the same length, got {lo_arr.size} and {hi_arr.size}")
        if np.any(lo_arr > hi_arr):
            raise ValueError(f"Box needs lo <= hi in every dimension, got lo={lo_arr.tolist()}, hi={hi_arr.tolist()}")
        _freeze(self, lo=lo_arr, hi=hi_arr)

    @property
    def dim(self) -> int:
        return int(self.lo.size)

    @property
    def center(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def half_width(self) -> np.ndarray:
        return 0.5 * (self.hi - self.lo)

    def extreme_point(self, direction):
        """argmax over the box of ``direction . a``: hi where direction >= 0, else lo."""
        direction = jnp.asarray(direction)
        return jnp.where(direction >= 0, jnp.asarray(self.hi, direction.dtype), jnp.asarray(self.lo, direction.dtype))

    def support(self, direction):
        """max over the box of ``direction . a``."""
        return jnp.sum(direction * self.extreme_point(direction), axis=-1)

    def sample(self, key, shape=(), dtype=jnp.float32):
        return jax.random.uniform(key, tuple(shape) + (self.dim,), dtype, jnp.asarray(self.lo, dtype), jnp.asarray(self.hi, dtype))

    def clip(self, a):
        a = jnp.asarray(a)
        return jnp.clip(a, jnp.asarray(self.lo, a.dtype), jnp.asarray(self.hi, a.dtype))

    def contains(self, a, atol: float = 1e-6):
        a = jnp.asarray(a)
        return jnp.all((a >= self.lo - atol) & (a <= self.hi + atol), axis=-1)

    def __repr__(self) -> str:
        return f"Box(lo={self.lo.tolist()}, hi={self.hi.tolist()})"


@dataclass(frozen=True, eq=False)
class Ball:
    """Euclidean ball ``{a : ||a - center|| <= radius}``."""

    center: np.ndarray
    radius: float

    def __init__(self, center, radius):
        center_arr = _as_vector("center", center)
        radius = float(radius)
        if not radius >= 0.0:
            raise ValueError(f"Ball radius must be >= 0, got {radius}")
        _freeze(self, center=center_arr, radius=radius)

    @property
    def dim(self) -> int:
        return int(self.center.size)

    def extreme_point(self, direction):
        """argmax over the ball of ``direction . a``: centre + radius * direction / |direction|."""
        direction = jnp.asarray(direction)
        sq = jnp.sum(direction**2, axis=-1, keepdims=True)
        safe = sq > 0
        # Double-where keeps the gradient finite at direction = 0.
        norm = jnp.sqrt(jnp.where(safe, sq, 1.0))
        unit = jnp.where(safe, direction / norm, 0.0)
        return jnp.asarray(self.center, direction.dtype) + self.radius * unit

    def support(self, direction):
        return jnp.sum(direction * self.extreme_point(direction), axis=-1)

    def sample(self, key, shape=(), dtype=jnp.float32):
        k_dir, k_rad = jax.random.split(key)
        shape = tuple(shape)
        g = jax.random.normal(k_dir, shape + (self.dim,), dtype)
        g = g / jnp.maximum(jnp.linalg.norm(g, axis=-1, keepdims=True), 1e-12)
        r = self.radius * jax.random.uniform(k_rad, shape + (1,), dtype) ** (1.0 / self.dim)
        return jnp.asarray(self.center, dtype) + r * g

    def clip(self, a):
        a = jnp.asarray(a)
        c = jnp.asarray(self.center, a.dtype)
        offset = a - c
        norm = jnp.linalg.norm(offset, axis=-1, keepdims=True)
        scale = jnp.where(norm > self.radius, self.radius / jnp.maximum(norm, 1e-30), 1.0)
        return c + offset * scale

    def contains(self, a, atol: float = 1e-6):
        a = jnp.asarray(a)
        return jnp.linalg.norm(a - self.center, axis=-1) <= self.radius + atol

    def __repr__(self) -> str:
        return f"Ball(center={self.center.tolist()}, radius={self.radius})"


InputSet = Box | Ball
