"""HJI variational-inequality residuals, in time-to-go ``tau = T - t``.

With ``H(x, p) = max_u min_d p . f(x, u, d)`` and ``pde = dV/dtau - H(x, grad V)``
(``madr.objectives`` gives each objective's form):

* avoid (V = min over time of l; safe set V > 0): ``max{ pde, V - l } = 0``;
* follow (V = max over time of l): ``min{ pde, V - l } = 0``;
* reach (V = max over time of h = -g): ``min{ pde, V - h } = 0``;
* reach-avoid: ``max{ min{ pde, V - h }, V - l } = 0``.

The avoid form is the paper's ``min{ dV/dt + H, l - V } = 0`` after ``tau = T - t``
(``docs/conventions.md`` has the derivations). Every method's PDE loss uses
``hji_residual``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from madr.objectives import OBJECTIVES, check_objective_for_system  # noqa: F401  (OBJECTIVES re-exported)
from madr.systems.base import System


def hji_residual(system: System, objective: str, xs, values, dvdtau, dvdx):
    """Pointwise residual, shape (B,); zero where V solves the VI."""
    obj = check_objective_for_system(objective, system)
    ham = system.batch_hamiltonian(xs, dvdx)
    l, h = jax.vmap(lambda x: obj.margins(system, x))(xs)
    return obj.residual(dvdtau - ham, values, l, h)


def pde_loss(residual, kind: str = "l1"):
    """Mean |residual| ('l1', DeepReach's choice) or mean residual^2 ('l2')."""
    if kind == "l1":
        return jnp.mean(jnp.abs(residual))
    if kind == "l2":
        return jnp.mean(residual**2)
    raise ValueError(f"pde loss must be l1 or l2; got {kind!r}")
