"""Whether two game fingerprints (``madr.systems.provenance.fingerprint``) describe the same game.

NumPy only, so that a deployed filter (``madr.deploy``) can refuse another game's artefacts without JAX.
"""
from __future__ import annotations

import numpy as np


def game_difference(a: dict | None, b: dict | None, what=("run", "grid")) -> str | None:
    """How fingerprints ``a`` and ``b`` differ, in one line; ``None`` if they describe the same game.

    A missing fingerprint (files written before madr recorded them) compares equal.
    """
    if not a or not b:
        return None
    wa, wb = what
    for key in ("state_dim", "control_dim", "disturbance_dim"):
        if a.get(key) != b.get(key):
            return f"{key}: {wa} has {a.get(key)}, {wb} has {b.get(key)}"
    for key in ("control_set", "disturbance_set"):
        if a.get(key) != b.get(key):
            return f"{key}: {wa} has {a.get(key)}, {wb} has {b.get(key)}"
    pa, pb = np.asarray(a["probe"]), np.asarray(b["probe"])
    if pa.shape != pb.shape or not np.allclose(pa, pb, rtol=1e-4, atol=1e-5):
        return (f"dynamics or failure set differ ({wa}: {a.get('class')} {a.get('name')}, {wb}: {b.get('class')} "
                f"{b.get('name')}; l, f, g, w disagree at the probe states)")
    ta, tb = a.get("target_probe"), b.get("target_probe")
    if (ta is None) != (tb is None):
        return (f"target: {wa} {'has' if ta is not None else 'has no'} target g(x), {wb} "
                f"{'has' if tb is not None else 'has no'} target")
    if ta is not None and (np.shape(ta) != np.shape(tb) or not np.allclose(ta, tb, rtol=1e-4, atol=1e-5)):
        return f"target sets differ ({wa}: {a.get('name')}, {wb}: {b.get('name')}; g disagrees at the probe states)"
    return None
