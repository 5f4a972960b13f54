"""How much the slice lattice moves the published Dubins fractions: edge-inclusive vs cell-centred.

    .venv/bin/python benchmarks/slice_bias.py --grid runs/grid_dubins_101.npz [--runs RUN ...]

Until this change the paper's slice was ``np.linspace(-1.5, 1.5, n)`` in x_r and y_r with every point
counted once, so the two edge rows and columns stood for half-cells at full weight. The unsafe set
(|p_r| <~ 1.1 m) never reaches the edges, so its area fraction came out about ((n - 1) / n)^2 too small.
The lattice is now cell-centred (``madr.systems.dubins.cell_centres``). This prints the grid's unsafe
fraction on both lattices and on a 4x finer cell-centred one (the reference), and, for each run, the
learned unsafe volume and the safe- and unsafe-set IOUs on both lattices.
"""
from __future__ import annotations

import argparse

import jax.numpy as jnp
import numpy as np

from madr.batching import map_chunks
from madr.evaluate.brt import set_metrics
from madr.grid import GridSolution, lifted_value
from madr.systems import make_system
from madr.systems.dubins import dubins_slice_states


def edge_lattice(n_xy: int, n_psi: int, extent: float = 1.5) -> np.ndarray:
    """The old slice: x_r, y_r on ``linspace(-extent, extent, n_xy)`` (both edges), evader at the origin."""
    x6, rel = dubins_slice_states(n_xy, n_psi, extent)
    xr = np.linspace(-extent, extent, n_xy)
    X, Y = np.meshgrid(xr, xr, indexing="ij")
    x6[:, 3] = np.repeat(X.ravel(), n_psi)
    x6[:, 4] = np.repeat(Y.ravel(), n_psi)
    return x6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", required=True)
    ap.add_argument("--runs", nargs="*", default=[])
    args = ap.parse_args()
    grid = GridSolution.load(args.grid)
    system = make_system("dubins6d")
    lattices = {"edges 121": edge_lattice(121, 72), "cell-centred 121": dubins_slice_states(121, 72)[0],
                "cell-centred 484 (reference)": dubins_slice_states(484, 72)[0]}
    grid_v = {k: map_chunks(lambda x: lifted_value(grid, x, -1, system), xs) for k, xs in lattices.items()}
    print("| lattice | grid unsafe fraction |")
    print("|---|---:|")
    for k, v in grid_v.items():
        print(f"| {k} | {100 * np.mean(v <= 0):.3f}% |")
    if not args.runs:
        return
    from madr.training import load_value

    print("\n| run | lattice | learned unsafe | safe IOU | unsafe IOU |")
    print("|---|---|---:|---:|---:|")
    for run in args.runs:
        tv = load_value(run)
        for k in ("edges 121", "cell-centred 121"):
            xs = lattices[k]
            vl = map_chunks(lambda x: tv.value(x, jnp.full(x.shape[0], grid.taus[-1], jnp.float32)), xs)
            m = set_metrics(vl, grid_v[k])
            print(f"| {run} | {k} | {100 * m['learned_unsafe_volume']:.2f}% | {m['iou']:.4f} | "
                  f"{m['iou_unsafe']:.4f} |")


if __name__ == "__main__":
    main()
