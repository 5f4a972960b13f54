"""Whole-box truth: a certified set against the grid value over the whole sampling box, where that is exact.

A grid is the truth at a state when the system's ``reduction()`` is exact
(``Reduction.exact``: Dubins without walls) and the reduced state lies inside
the grid's domain (its non-periodic axes; outside, interpolation clamps and is
not the value). Over ``n`` uniform samples of the sampling box, at time-to-go
``tau``, with ``S = {V >= delta}`` the certified set and ``T = {V_grid > 0}``
the truly safe set:

* ``true_safe_share = P(T)``, ``certified_share = P(S)``;
* ``recovery = P(S and T) / P(T)``: how much of the truly safe set is certified;
* ``certified_false_safe = P(S and V_grid <= 0)``: certified but unsafe;
* ``boundary_recovery``: ``recovery`` restricted to the contested band
  ``0 < V_grid <= band`` (states far from the capture set are safe for any
  controller and make whole-box recovery easy);

the same for the uncorrected set ``{V >= 0}`` (``uncorrected_*``). Shares are
unbiased estimates over the samples (each a plain mean of indicators).
Where the truth is not exact everywhere, ``exact`` is false and ``reason``
says why; the shares are then over the samples inside the grid only, flagged.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from madr.batching import map_chunks
from madr.grid import GridSolution, is_lifted

BAND = 0.5


def truth_coverage(system, grid: GridSolution) -> tuple[bool, str]:
    """``(exact, reason)``: whether the grid's value is the system's value wherever the reduced state is inside
    the grid (an exact reduction, or a grid of the system itself)."""
    if not is_lifted(grid):
        return True, "grid of the system itself"
    options = grid.settings.get("reduction", {}).get("options", {})
    red = system.reduction(**options)
    if red is None:
        return False, f"{system.name} declares no reduction"
    if not red.exact:
        return False, f"the reduction is not exact for {system.name} ({red.note})"
    return True, f"exact reduction ({red.note})"


def share_metrics(v_learned: np.ndarray, v_grid: np.ndarray, delta: float, band: float = BAND) -> dict:
    """The shares of the module docstring for equally weighted points (``v_*`` (B,))."""
    v_learned, v_grid = np.asarray(v_learned), np.asarray(v_grid)
    safe = v_grid > 0
    contested = safe & (v_grid <= band)
    out = {"points": int(v_learned.size), "true_safe_share": float(np.mean(safe)),
           "band_share": float(np.mean(contested))}
    for name, level in (("certified", delta), ("uncorrected", 0.0)):
        s = v_learned >= level
        out[f"{name}_share"] = float(np.mean(s))
        out[f"{name}_false_safe"] = float(np.mean(s & ~safe))
        out[f"{name}_recovery"] = float(np.mean(s & safe) / np.mean(safe)) if safe.any() else None
        out[f"{name}_boundary_recovery"] = (float(np.mean(s & contested) / np.mean(contested))
                                            if contested.any() else None)
    out["recovery"], out["boundary_recovery"] = out["certified_recovery"], out["certified_boundary_recovery"]
    return out


def whole_box(trained, grid: GridSolution, tau: float, delta: float, n: int = 1_000_000, seed: int = 0,
              band: float = BAND, chunk: int = 50_000) -> dict:
    """Shares of ``{V(., tau) >= delta}`` and ``{V >= 0}`` against the grid over ``n`` uniform box samples (see
    the module docstring). ``seed`` draws the samples; it is not a seed any certificate or training used."""
    system = trained.system
    k = grid.tau_index(tau)
    exact, reason = truth_coverage(system, grid)
    xs = np.asarray(system.sample_states(jax.random.fold_in(jax.random.PRNGKey(seed), 31_337), n))
    if is_lifted(grid):
        options = grid.settings.get("reduction", {}).get("options", {})
        red = system.reduction(**options)
        reduced = map_chunks(jax.vmap(red.lift), xs, chunk)
    else:
        reduced = xs
    inside = grid.inside(reduced)
    v_learned = map_chunks(lambda x: trained.value(x, jnp.full(x.shape[0], tau, jnp.float32)), xs, chunk)
    v_grid = map_chunks(lambda r: grid.interpolate(r, k), np.asarray(reduced), chunk)  # = lifted_value(grid, xs)
    keep = inside  # a non-finite learned value is never certified (-inf below), not left out
    out = {"n": int(n), "seed": int(seed), "tau": float(tau), "delta": float(delta), "band": float(band),
           "exact": bool(exact and inside.all()), "reason": reason,
           "outside_grid_share": float(np.mean(~inside)), "value_nonfinite_share": float(np.mean(~np.isfinite(v_learned))),
           **share_metrics(np.where(np.isfinite(v_learned), v_learned, -np.inf)[keep], v_grid[keep], delta, band)}
    if not inside.all():
        out["reason"] += (f"; {100 * out['outside_grid_share']:.2f}% of the samples fall outside the grid's domain and "
                          f"are left out of the shares")
    if not exact:
        for key in list(out):
            if key.endswith(("recovery", "false_safe")) or key in ("true_safe_share", "band_share"):
                out[key] = None
    return out
