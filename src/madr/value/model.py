"""Value function with the exact boundary condition.

``V(x, tau) = V0(x) + bc_scale * tau * NN(tau / T, encode(x))``, with
``tau = T - t`` the time-to-go in seconds and ``V0`` the objective's terminal
value (``madr.objectives``: ``l`` for avoid and follow, ``h = -g`` for reach,
``min(l, h)`` for reach-avoid), so ``V(x, 0) = V0(x)`` exactly.
With ``boundary_feature`` the network also reads ``V0(x)`` itself,
``NN(tau / T, encode(x), V0(x))``: a failure set that is a minimum of several
parts (a capture disc and arena walls) puts the kinks of ``l`` into
``(V - l) / tau``, and a smooth network of a kinked input represents them
where one of ``x`` alone has to build them from sines. With
``reduction_feature`` it also reads the encoded reduced state of the
system's own ``reduction()`` hook (Dubins: the pursuer's pose in the
evader's frame), the coordinates in which the game's value mostly lives,
so the network need not learn the frame change from sines of ``x``.
With ``project`` the output is projected onto the bounds every value of its
objective obeys, ``V = backward(l, h, raw)`` (the objective's one-step
recursion, ``madr.objectives``): ``min(l, raw)`` for avoid, ``max(l, raw)``
for follow, ``max(h, raw)`` for reach, ``min(l, max(h, raw))`` for
reach-avoid. The true value is a fixed point of that map and the map is a
clip to an interval that holds it, so the projected value is nowhere further
from the truth than the raw one; the boundary condition stays exact.
``project="read"`` projects the value only where it is read: ``V`` is the
projected value, every derivative of it (``grad_x V``, so ``u*`` and ``d*``,
and ``dV/dtau``) the raw network's, and the model training fits
(``fitted``) is the raw one, so such a run trains exactly as ``project=False``.
The clip changes the value's sign only on states whose answer the margins
already give (inside the failure set: lost; in the target and outside it:
won), where a margin's gradient is no guide to the game.
``value_and_grads`` returns ``V``, ``dV/dtau`` and ``grad_x V`` from one
forward and one backward pass.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from madr.objectives import check_objective_for_system, get_objective
from madr.systems.base import Reduction, System
from madr.value.network import SineNetwork


@dataclass(frozen=True)
class ValueModel:
    system: System
    network: SineNetwork
    bc_scale: float = 1.0
    boundary_feature: bool = False
    reduction: Reduction | None = None
    objective: str = "avoid"
    project: bool | str = False  # False, True or "read"

    def __post_init__(self):
        check_objective_for_system(self.objective, self.system)
        problem = project_problem("project", self.project)
        if problem:
            raise ValueError(problem)

    @property
    def fitted(self) -> "ValueModel":
        """The model training fits: this one, or for ``project="read"`` the raw one (``project=False``)."""
        return dataclasses.replace(self, project=False) if self.project == "read" else self

    @classmethod
    def build(cls, system: System, width: int = 512, depth: int = 3, omega0: float = 30.0,
              bc_scale: float = 1.0, sine_impl: str = "auto", boundary_feature: bool = False,
              reduction_feature: bool = False, objective: str = "avoid",
              project: bool | str = False) -> "ValueModel":
        reduction = feature_reduction(system) if reduction_feature else None
        net = SineNetwork(cls.input_dim(system, boundary_feature, reduction_feature), width, depth, omega0,
                          sine_impl)
        return cls(system, net, bc_scale, boundary_feature, reduction, objective, project)

    @staticmethod
    def input_dim(system: System, boundary_feature: bool = False, reduction_feature: bool = False) -> int:
        """Network inputs: tau / T, ``encode(x)``, with ``boundary_feature`` ``V0(x)``, and with
        ``reduction_feature`` the reduced system's ``encode(lift(x))``."""
        extra = feature_reduction(system).system.encoding_dim if reduction_feature else 0
        return 1 + system.encoding_dim + int(boundary_feature) + extra

    def init(self, key):
        return self.network.init(key)

    def terminal(self, x):
        """``V(x, 0)`` of one state: the objective's terminal value (``l(x)`` for avoid)."""
        return get_objective(self.objective).terminal_value(self.system, x)

    def network_input(self, x, tau):
        parts = [jnp.reshape(tau / self.system.horizon, (1,)).astype(x.dtype), self.system.encode(x)]
        if self.boundary_feature:
            parts.append(jnp.reshape(self.terminal(x), (1,)).astype(x.dtype))
        if self.reduction is not None:
            parts.append(self.reduction.system.encode(self.reduction.lift(x)).astype(x.dtype))
        return jnp.concatenate(parts)

    def value(self, params, x, tau):
        """V at one state ``x`` (n,) and time-to-go ``tau`` (scalar)."""
        # terminal(x) is computed here and in network_input, as before `project` existed: one shared V0 node
        # would sum its two gradients in another order, and every stored run would change in its last bits.
        nn = self.network.apply(params, self.network_input(x, tau))
        raw = self.terminal(x) + self.bc_scale * tau * nn
        if not self.project:
            return raw
        objective = get_objective(self.objective)
        projected = objective.backward(*objective.margins(self.system, x), raw)
        return read_projected(raw, projected) if self.project == "read" else projected

    def batch_value(self, params, xs, taus):
        return jax.vmap(self.value, in_axes=(None, 0, 0))(params, xs, taus)

    def value_and_grads(self, params, xs, taus):
        """Batched ``(V, dV/dtau, grad_x V)`` of shapes (B,), (B,), (B, n)."""

        def one(x, tau):
            v, (dtau, dx) = jax.value_and_grad(self.value, argnums=(2, 1))(params, x, tau)
            return v, dtau, dx

        return jax.vmap(one)(xs, taus)


def project_problem(name: str, v) -> str | None:
    """``None`` if ``v`` is a ``project`` setting (true, false or "read"), else one line naming ``name``."""
    if not (isinstance(v, bool) or v == "read"):  # 1 == True: a bare membership test would let 1 and 0.0 through
        return f"{name} must be true, false or read, got {v!r}"


@jax.custom_jvp
def read_projected(raw, projected):
    """``projected``, with the derivatives of ``raw``: the value a ``project="read"`` model reports."""
    return projected


@read_projected.defjvp
def _read_projected_jvp(primals, tangents):
    (_, projected), (raw_dot, _) = primals, tangents
    return projected, raw_dot


def feature_reduction(system: System) -> Reduction:
    """The system's default ``reduction()``, for ``reduction_feature``; a system without one is refused."""
    reduction = system.reduction()
    if reduction is None:
        raise ValueError(f"model.reduction_feature needs a system with a reduction() hook; {system.name} has none "
                         f"(allowed: false)")
    return reduction
