"""Backward-reachable-tube metrics of a learned value against grid ground truth.

Sets are compared at one time-to-go (default: the full horizon): the unsafe
set is ``V <= 0``, the safe set ``V > 0``. Volumes are fractions of the
evaluated region; every point has equal weight (a uniform lattice or uniform
samples), so fractions are volume fractions.

* ``iou``: intersection over union of the **safe** sets (the paper's IOU
  column: with most of a slice safe, the safe sets are what the paper compares);
* ``iou_unsafe``: the same for the unsafe sets;
* ``false_safe``: fraction learned safe but unsafe on the grid (the
  dangerous error); ``false_unsafe``: learned unsafe but safe on the grid.

The points are the system's ``evaluation_slice`` where it declares one
(Dubins: the paper's slice, evader at the arena centre with heading
``evader_heading``, pursuer at relative pose ``(x_r, y_r, psi)`` over
``[-1.5, 1.5]^2 x [-pi, pi)``), else uniform samples of the sampling box.
A run and a grid that describe different games are refused.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from madr.batching import map_chunks
from madr.grid import GridSolution, is_lifted, lifted_value
from madr.systems.dubins import dubins_slice_states  # noqa: F401 (re-exported)
from madr.systems.provenance import fingerprint, game_difference


def set_metrics(v_learned, v_grid) -> dict:
    """Volume and overlap figures for two value arrays over the same equally weighted points."""
    vl, vg = np.asarray(v_learned).ravel(), np.asarray(v_grid).ravel()
    if vl.shape != vg.shape:
        raise ValueError(f"value arrays differ in size: {vl.size} vs {vg.size}")
    safe_l, safe_g = vl > 0, vg > 0

    def iou(a, b):
        union = np.count_nonzero(a | b)
        return float(np.count_nonzero(a & b) / union) if union else 1.0

    return {
        "points": int(vl.size),
        "grid_unsafe_volume": float(np.mean(~safe_g)),
        "learned_unsafe_volume": float(np.mean(~safe_l)),
        "iou": iou(safe_l, safe_g),
        "iou_unsafe": iou(~safe_l, ~safe_g),
        "false_safe": float(np.mean(safe_l & ~safe_g)),
        "false_unsafe": float(np.mean(~safe_l & safe_g)),
    }


def check_grid_matches(system, grid: GridSolution, objective: str | None = None) -> None:
    """Refuse (``ValueError``) a system and a grid that describe different games, naming the difference, and a
    grid of another ``objective`` (avoid / follow) where one is given.

    A lifted grid (of a system's ``reduction()``) is checked on the reduced game it solves where it records
    one: then one grid serves every system with the same reduced game (Dubins with and without walls; whether
    it is exact for a system is ``Reduction.exact``). Grids written before madr recorded the game
    (``settings["game"]``; ``GridSolution.load`` accepts them only when asked) are checked by system name only."""
    if objective is not None and grid.objective != objective:
        raise ValueError(f"the grid solves the {grid.objective} objective, the value is of the {objective} "
                         f"objective: they are different games (solve the grid for objective {objective})")
    reduced = grid.settings.get("reduction", {}).get("game") if is_lifted(grid) else None
    try:
        red = system.reduction(**grid.settings["reduction"].get("options", {})) if reduced else None
    except (TypeError, ValueError):  # the system's reduction takes other options: not this grid's game
        red = None
    if red is not None:
        diff = game_difference(fingerprint(red.system), reduced, ("run's reduced game", "grid"))
    else:
        diff = game_difference(fingerprint(system), grid.settings.get("game"), ("run", "grid"))
    if diff:
        raise ValueError(f"the run and the grid describe different games: {diff}")
    if not is_lifted(grid) and not grid.settings.get("game") and grid.system_name != system.name:
        raise ValueError(f"grid is for {grid.system_name}, learned value for {system.name}")


def brt_metrics(trained, grid: GridSolution, tau: float | None = None, n_xy: int = 121, n_psi: int = 72,
                n_samples: int = 200_000, seed: int = 0, evader_heading: float = 0.0) -> dict:
    """Compare a learned value (``madr.training.TrainedValue``) with a grid solution at time-to-go ``tau``.

    The points are the system's ``evaluation_slice`` where it declares one (Dubins: ``n_xy``, ``n_psi``,
    ``evader_heading``), else ``n_samples`` uniform samples of the sampling box.
    """
    tau = float(grid.taus[-1] if tau is None else tau)
    k = grid.tau_index(tau)
    system = trained.system
    if system.horizon < tau - 1e-9:
        raise ValueError(f"tau={tau} exceeds the learned value's horizon {system.horizon}")
    check_grid_matches(system, grid, trained.config.objective)
    learned = lambda xs: trained.value(xs, jnp.full(xs.shape[0], tau, jnp.float32))
    slc = system.evaluation_slice(n_xy=n_xy, n_psi=n_psi, evader_heading=evader_heading)
    if slc is not None:
        xs = slc.states
        region = {"region": slc.description, "resolution": slc.resolution, **slc.info}
    else:
        xs = np.asarray(system.sample_states(jax.random.PRNGKey(seed), n_samples))
        region = {"region": "uniform samples of the sampling box", "resolution": n_samples, "seed": seed}
    if not is_lifted(grid):
        outside = ~grid.inside(xs)
        if outside.any():
            lo, hi = ([round(float(a[i]), 3) for a in grid.axes] for i in (0, -1))
            raise ValueError(f"{100 * outside.mean():.1f}% of the evaluation states lie outside the grid's domain "
                             f"{lo}..{hi}; solve the grid over the run's sampling box")
    vl = map_chunks(learned, xs)
    vg = map_chunks(lambda x: lifted_value(grid, x, k, system), xs)
    return {"tau": tau, **region, **set_metrics(vl, vg)}
