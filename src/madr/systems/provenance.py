"""What game a run or a grid describes, so that two things are only compared when they describe the same one.

``fingerprint(system)`` records the class, dimensions, horizon, sampling
box, input sets and the system's own numbers (``l``, ``f``, ``g``, ``w``) at
a few fixed probe states (standard normal, the same for every system of a
dimension); ``game_difference(a, b)`` says how two fingerprints differ
(``None``: the same game up to float rounding). The game is the dimensions,
the input sets, the dynamics, the failure set and, where the system declares
one, the target (``target_probe``; absent for systems without, so their
fingerprints are unchanged): the horizon and the
sampling box are recorded but do not make another game (``V(x, tau)`` does
not depend on ``T``, and the box is only where a network learns).
A fingerprint is plain JSON, stored in checkpoint metadata and grid headers.
"""
from __future__ import annotations

import numpy as np

from madr.game_identity import game_difference  # noqa: F401  (re-exported)
from madr.systems.base import System

_PROBES = 4


def _set_summary(s) -> dict:
    out = {"type": type(s).__name__}
    for attr in ("lo", "hi", "center", "radius"):
        if hasattr(s, attr):
            out[attr] = np.asarray(getattr(s, attr), float).round(9).tolist()
    return out


def fingerprint(system: System) -> dict:
    """A JSON-able description of the game ``system`` defines (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    box = system.sampling_box
    rng = np.random.default_rng(20_241_214)
    xs = jnp.asarray(rng.standard_normal((_PROBES, system.state_dim)), jnp.float32)
    ones_u = jnp.ones(system.control_dim, jnp.float32)
    ones_d = jnp.ones(system.disturbance_dim, jnp.float32)
    probe = jax.vmap(lambda x: jnp.concatenate([
        system.boundary(x)[None], system.f(x), system.g(x) @ ones_u, system.w(x) @ ones_d]))(xs)
    out = {
        "class": f"{type(system).__module__}:{type(system).__qualname__}",
        "name": system.name,
        "state_dim": system.state_dim,
        "control_dim": system.control_dim,
        "disturbance_dim": system.disturbance_dim,
        "horizon": float(system.horizon),
        "sampling_box": [np.asarray(box.lo, float).round(9).tolist(), np.asarray(box.hi, float).round(9).tolist()],
        "control_set": _set_summary(system.control_set),
        "disturbance_set": _set_summary(system.disturbance_set),
        "probe": np.asarray(probe, float).round(7).tolist(),
    }
    if system.has_target:
        out["target_probe"] = np.asarray(jax.vmap(system.target)(xs), float).round(7).tolist()
    return out
