"""Learned values: what ``madr.training.load_value`` returns for the value methods (a ``TrainedValue``), as
opposed to an ISAACS agent (actors and a critic Q(x, u, d): no V(x, tau) to differentiate or filter with).

Tell them apart with ``isinstance(run, LearnedValue)``, or ``require_learned_value``.
"""
from __future__ import annotations

import hashlib
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class LearnedValue(Protocol):
    """A loaded run with a value network: ``model`` (a ``madr.value.ValueModel``), its ``params``, and
    ``value(xs, taus)`` = V at states ``xs`` (n, state_dim) and times-to-go ``taus`` (n,) in seconds; like every
    loaded run also ``config``, ``system``, ``step`` and ``meta``."""

    model: Any
    params: Any
    config: Any
    system: Any
    step: int
    meta: dict

    def value(self, xs, taus): ...


def require_learned_value(run, need: str, name: str | None = None, error: type[Exception] = ValueError) -> LearnedValue:
    """``run`` if it is a ``LearnedValue``; else ``error("<need>; <name> is a <method> run")``, or without
    ``name`` ``error("<need>; a <method> run has none")``."""
    if isinstance(run, LearnedValue):
        return run
    method = run.config.method
    raise error(f"{need}; {name} is a {method} run" if name is not None else f"{need}; a {method} run has none")


def params_digest(params) -> str:
    """sha256 over a network's parameter arrays (each leaf's dtype, shape and bytes, in pytree order): the
    identity a ``verify.json`` records of the parameters it certified, so that it is never read for another
    network with the same step count."""
    import jax

    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(params):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()
