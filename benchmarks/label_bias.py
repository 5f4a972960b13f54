"""Bias of a run's latest MPC labels against the grid value (Dubins).

    .venv/bin/python benchmarks/label_bias.py RUN_DIR --grid runs/grid_dubins_101.npz

Reads the datasets stored in the run's newest checkpoint and compares each
label with the lifted grid value at the label's state and time-to-go
(linear in time between stored grid times). The grid is the wall-free game
while labels include the walls in l, so only labels where the two agree are
used: evader at least 1.5 m from every wall (it cannot reach one within 3 s
at 0.5 m/s) and |V_DP| < 0.4 (below any wall distance, so the walls do not
set the value). Positive bias = label above the true value (optimistic).
"""
from __future__ import annotations

import argparse

import numpy as np

from madr.grid import GridSolution, lifted_value
from madr.training.checkpoint import latest_checkpoint, read_checkpoint


def grid_value(grid: GridSolution, xs, taus):
    v = np.stack([np.asarray(lifted_value(grid, xs, k)) for k in range(len(grid.taus))])  # (T, B)
    k = np.clip(np.searchsorted(grid.taus, taus) - 1, 0, len(grid.taus) - 2)
    w = (taus - grid.taus[k]) / (grid.taus[k + 1] - grid.taus[k])
    idx = np.arange(len(taus))
    return (1 - w) * v[k, idx] + w * v[k + 1, idx]


def far_from_walls(xs) -> np.ndarray:
    """Evader at least 1.5 m from every wall (x in [-3, 3], y in [-2, 2]): it cannot reach one within 3 s at
    0.5 m/s, so there the wall-free grid value is the game's."""
    return (np.abs(xs[:, 0]) <= 3.0 - 1.5) & (np.abs(xs[:, 1]) <= 2.0 - 1.5)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--grid", required=True)
    args = ap.parse_args()
    grid = GridSolution.load(args.grid)
    ck = read_checkpoint(latest_checkpoint(args.run))
    extra = ck["extra"]
    print(f"# {args.run}, step {ck['step']}")
    print("| perspective | labels used | mean label - V_DP | median | share above V_DP + 0.02 | share below V_DP - 0.02 |")
    print("|---|---:|---:|---:|---:|---:|")
    for p in ("control", "disturbance"):
        if f"{p}.xs" not in extra:
            continue
        n = int(extra[f"{p}.count"])
        xs, taus, vals = extra[f"{p}.xs"][:n], extra[f"{p}.taus"][:n], extra[f"{p}.values"][:n]
        central = far_from_walls(xs)
        xs, taus, vals = xs[central], taus[central], vals[central]
        vg = grid_value(grid, xs, taus)
        near = np.abs(vg) < 0.4
        err = vals[near] - vg[near]
        print(f"| {p} | {len(err)} | {err.mean():+.4f} | {np.median(err):+.4f} | {np.mean(err > 0.02):.1%} | "
              f"{np.mean(err < -0.02):.1%} |")


if __name__ == "__main__":
    main()
