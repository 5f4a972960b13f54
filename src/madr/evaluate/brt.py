"""Backward-reachable-tube metrics of a learned value against grid ground truth.

Sets are compared at one time-to-go (default: the full horizon): the unsafe
set is ``V <= 0``, the safe set ``V > 0``. Volumes are fractions of the
evaluated region; every point has equal weight (a uniform lattice or uniform
samples), so fractions are volume fractions.

* ``iou``: intersection over union of the **safe** sets (the paper's IOU
  column; see issue 3 for why it cannot be an unsafe-set IOU);
* ``iou_unsafe``: the same for the unsafe sets;
* ``false_safe``: fraction learned safe but unsafe on the grid (the
  dangerous error); ``false_unsafe``: learned unsafe but safe on the grid.

Dubins (solved through the relative reduction) uses the paper's slice:
evader at the arena centre with heading ``evader_heading``, pursuer at
relative pose ``(x_r, y_r, psi)`` over ``[-1.5, 1.5]^2 x [-pi, pi)``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from madr.grid import GridSolution, lifted_value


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


def dubins_slice_states(n_xy: int = 121, n_psi: int = 72, extent: float = 1.5, evader_heading: float = 0.0,
                        evader_position=(0.0, 0.0)):
    """6D states of the paper's slice and their relative poses, shapes (n_xy^2 n_psi, 6) and (.., 3)."""
    xr = np.linspace(-extent, extent, n_xy)
    psi = np.linspace(-np.pi, np.pi, n_psi, endpoint=False)
    X, Y, P = np.meshgrid(xr, xr, psi, indexing="ij")
    rel = np.stack([X.ravel(), Y.ravel(), P.ravel()], -1)
    c, s = np.cos(evader_heading), np.sin(evader_heading)
    ex, ey = evader_position
    x6 = np.empty((rel.shape[0], 6))
    x6[:, 0], x6[:, 1], x6[:, 2] = ex, ey, evader_heading
    x6[:, 3] = ex + c * rel[:, 0] - s * rel[:, 1]
    x6[:, 4] = ey + s * rel[:, 0] + c * rel[:, 1]
    x6[:, 5] = np.mod(evader_heading + rel[:, 2] + np.pi, 2 * np.pi) - np.pi
    return x6.astype(np.float32), rel.astype(np.float32)


def _batched(fn, xs, chunk: int = 32768):
    """Evaluate ``fn`` compiled once on fixed-size chunks (the last one padded)."""
    fn = jax.jit(fn)
    n = len(xs)
    pad = (-n) % chunk
    xs = np.concatenate([xs, np.repeat(xs[-1:], pad, axis=0)]) if pad else xs
    return np.concatenate([np.asarray(fn(xs[i:i + chunk])) for i in range(0, len(xs), chunk)])[:n]


def brt_metrics(trained, grid: GridSolution, tau: float | None = None, n_xy: int = 121, n_psi: int = 72,
                n_samples: int = 200_000, seed: int = 0, evader_heading: float = 0.0) -> dict:
    """Compare a learned value (``madr.training.TrainedValue``) with a grid solution at time-to-go ``tau``."""
    tau = float(grid.taus[-1] if tau is None else tau)
    k = int(np.argmin(np.abs(grid.taus - tau)))
    if abs(grid.taus[k] - tau) > 1e-6:
        raise ValueError(f"tau={tau} not stored in the grid (stored: {np.round(grid.taus, 4).tolist()})")
    system = trained.system
    if system.horizon < tau - 1e-9:
        raise ValueError(f"tau={tau} exceeds the learned value's horizon {system.horizon}")
    lifted = grid.settings.get("lifted_from")
    learned = lambda xs: trained.value(xs, jnp.full(xs.shape[0], tau, jnp.float32))
    if lifted:
        x6, _ = dubins_slice_states(n_xy, n_psi, evader_heading=evader_heading)
        vl = _batched(learned, x6)
        vg = _batched(lambda xs: lifted_value(grid, xs, k), x6)
        region = {"region": "dubins slice: evader at arena centre, x_r, y_r in [-1.5, 1.5], psi all",
                  "resolution": [n_xy, n_xy, n_psi], "evader_heading": evader_heading}
    else:
        if grid.system_name != system.name:
            raise ValueError(f"grid is for {grid.system_name}, learned value for {system.name}")
        xs = np.asarray(system.sample_states(jax.random.PRNGKey(seed), n_samples))
        vl = _batched(learned, xs)
        vg = _batched(lambda x: grid.interpolate(x, k), xs)
        region = {"region": "uniform samples of the sampling box", "resolution": n_samples, "seed": seed}
    return {"tau": tau, **region, **set_metrics(vl, vg)}
