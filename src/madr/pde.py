"""HJI variational-inequality residuals, in time-to-go ``tau = T - t``.

With ``H(x, p) = max_u min_d p . f(x, u, d)``:

* avoid (V = min over time of l; safe set V > 0):
  ``max{ dV/dtau - H(x, grad V), V - l(x) } = 0``;
* follow (V = max over time of l):
  ``min{ dV/dtau - H(x, grad V), V - l(x) } = 0``.

These are the paper's ``min{ dV/dt + H, l - V } = 0`` after ``tau = T - t``
(``docs/conventions.md`` has the derivation). Every method's PDE loss uses
``hji_residual``.
"""
from __future__ import annotations

import jax.numpy as jnp

from madr.systems.base import System

OBJECTIVES = ("avoid", "follow")


def hji_residual(system: System, objective: str, xs, values, dvdtau, dvdx):
    """Pointwise residual, shape (B,); zero where V solves the VI."""
    ham = system.batch_hamiltonian(xs, dvdx)
    gap = values - system.batch_boundary(xs)
    pde = dvdtau - ham
    if objective == "avoid":
        return jnp.maximum(pde, gap)
    if objective == "follow":
        return jnp.minimum(pde, gap)
    raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}")


def pde_loss(residual, kind: str = "l1"):
    """Mean |residual| ('l1', DeepReach's choice) or mean residual^2 ('l2')."""
    if kind == "l1":
        return jnp.mean(jnp.abs(residual))
    if kind == "l2":
        return jnp.mean(residual**2)
    raise ValueError(f"pde loss must be l1 or l2; got {kind!r}")
