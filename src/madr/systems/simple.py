"""Small systems with known answers, for tests and for checking the pipeline.

Units are arbitrary (unit length, seconds).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from madr.sets import Ball, Box
from madr.systems.base import System


class Integrator1D(System):
    """x' = u + d, |u| <= u_max, |d| <= d_max; failure set |x| <= radius.

    With d_max > u_max the value is analytic away from x = 0:
    V(x, tau) = max(|x| - (d_max - u_max) tau, 0) - radius.
    """

    name = "integrator1d"

    def __init__(self, u_max: float = 0.5, d_max: float = 1.0, radius: float = 0.5, horizon: float = 1.0, extent: float = 2.0):
        self.u_max, self.d_max, self.radius = float(u_max), float(d_max), float(radius)
        self._setup(
            state_names=("x",),
            control_set=Box([-u_max], [u_max]),
            disturbance_set=Box([-d_max], [d_max]),
            sampling_box=Box([-extent], [extent]),
            horizon=horizon,
        )

    def f(self, x):
        return jnp.zeros_like(x)

    def g(self, x):
        return jnp.ones((1, 1), x.dtype)

    def w(self, x):
        return jnp.ones((1, 1), x.dtype)

    def boundary(self, x):
        return jnp.abs(x[0]) - self.radius

    def exact_value(self, x, tau):
        """Closed-form V(x, tau) (time-to-go tau), valid for d_max >= u_max."""
        rate = self.d_max - self.u_max
        return jnp.maximum(jnp.abs(x[..., 0]) - rate * tau, 0.0) - self.radius


class Point2D(System):
    """Planar point: x' = u + d, u in Ball(u_max), d in Ball(d_max); failure set ||x|| <= radius.

    With d_max >= u_max: V(x, tau) = max(||x|| - (d_max - u_max) tau, 0) - radius.
    """

    name = "point2d"

    def __init__(self, u_max: float = 0.5, d_max: float = 1.0, radius: float = 0.5, horizon: float = 1.0, extent: float = 2.0):
        self.u_max, self.d_max, self.radius = float(u_max), float(d_max), float(radius)
        self._setup(
            state_names=("x", "y"),
            control_set=Ball([0.0, 0.0], u_max),
            disturbance_set=Ball([0.0, 0.0], d_max),
            sampling_box=Box([-extent, -extent], [extent, extent]),
            horizon=horizon,
        )

    def f(self, x):
        return jnp.zeros_like(x)

    def g(self, x):
        return jnp.eye(2, dtype=x.dtype)

    def w(self, x):
        return jnp.eye(2, dtype=x.dtype)

    def boundary(self, x):
        return jnp.sqrt(jnp.sum(x**2) + 1e-12) - self.radius

    def exact_value(self, x, tau):
        rate = self.d_max - self.u_max
        r = jnp.sqrt(jnp.sum(x**2, axis=-1) + 1e-12)
        return jnp.maximum(r - rate * tau, 0.0) - self.radius


class DoubleIntegrator2D(System):
    """p' = v, v' = u + d, |u| <= u_max, |d| <= d_max; stay inside |p| < limit.

    l(x) = limit - |p|. For d_max < u_max the infinite-horizon safe set is
    ``|p| + v^2 / (2 (u_max - d_max)) < limit`` for v pointing outwards.
    """

    name = "double_integrator2d"

    def __init__(self, u_max: float = 1.0, d_max: float = 0.5, limit: float = 1.0, horizon: float = 1.0):
        self.u_max, self.d_max, self.limit = float(u_max), float(d_max), float(limit)
        self._setup(
            state_names=("p", "v"),
            control_set=Box([-u_max], [u_max]),
            disturbance_set=Box([-d_max], [d_max]),
            sampling_box=Box([-1.5 * limit, -2.0], [1.5 * limit, 2.0]),
            horizon=horizon,
        )

    def f(self, x):
        return jnp.stack([x[1], jnp.zeros_like(x[1])])

    def g(self, x):
        return jnp.array([[0.0], [1.0]], x.dtype)

    def w(self, x):
        return jnp.array([[0.0], [1.0]], x.dtype)

    def boundary(self, x):
        return self.limit - jnp.abs(x[0])
