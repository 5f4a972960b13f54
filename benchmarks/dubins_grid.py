"""Dubins pursuit-evasion ground truth: unsafe-set volume on the paper's slice over grid sizes and horizons.

    .venv/bin/python benchmarks/dubins_grid.py [--sizes 51,81,101] [--extent 4.0] [--speed 0.5]

Solves ``dubins_relative3d`` once per grid size (times-to-go every 0.5 s up to
3 s, WENO5 + TVD-RK3, ``very_high`` accuracy), then reports the fraction of
the slice x_r, y_r in [-1.5, 1.5], psi in [-pi, pi) with V <= 0, evaluated by
multilinear interpolation on a 121 x 121 x 72 lattice (``madr.evaluate.brt``),
and, as a cross-check of what "volume" counts, the fraction of grid nodes
inside the slice with V <= 0.
"""
from __future__ import annotations

import argparse
import resource

import numpy as np

from madr.evaluate.brt import dubins_slice_states
from madr.grid import lifted_value, solve_game
from madr.systems import make_system

HORIZONS = (0.5, 1.0, 2.0, 3.0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="51,81,101")
    ap.add_argument("--extent", type=float, default=4.0)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--n-xy", type=int, default=121)
    ap.add_argument("--n-psi", type=int, default=72)
    args = ap.parse_args()
    game = make_system("dubins6d_nowalls", speed=args.speed)
    rel = game.reduction(extent=args.extent).system
    taus = np.arange(0.0, 3.0 + 1e-9, 0.5)
    x6, _ = dubins_slice_states(args.n_xy, args.n_psi)
    print(f"# dubins_relative3d, speed {args.speed} m/s, capture radius {rel.capture_radius} m, "
          f"domain [-{args.extent}, {args.extent}]^2 x [-pi, pi); slice lattice {args.n_xy}^2 x {args.n_psi}")
    head = " | ".join(f"tau={h:g} s" for h in HORIZONS)
    print(f"| grid | spacing m | solve s | peak MB | {head} | nodes, tau=3 s |")
    print("|" + "---:|" * (5 + len(HORIZONS)))
    for size in map(int, args.sizes.split(",")):
        sol = solve_game(game, size, taus, reduction_options={"extent": args.extent}, spec="dubins6d_nowalls",
                         system_params={"speed": args.speed}, progress=False)
        vols = []
        for h in HORIZONS:
            k = int(np.argmin(np.abs(taus - h)))
            v = np.concatenate([np.asarray(lifted_value(sol, x6[i:i + 65536], k, game)) for i in range(0, len(x6), 65536)])
            vols.append(100 * np.mean(v <= 0))
        ax = sol.axes[0]
        inside = (np.abs(ax) <= 1.5 + 1e-9)
        node_vals = sol.values[-1][np.ix_(inside, inside, np.ones(len(sol.axes[2]), bool))]
        node_vol = 100 * np.mean(node_vals <= 0)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        cells = " | ".join(f"{v:.2f}%" for v in vols)
        print(f"| {size} | {ax[1] - ax[0]:.3f} | {sol.settings['solve_s']:.1f} | {peak:,.0f} | {cells} | {node_vol:.2f}% |",
              flush=True)


if __name__ == "__main__":
    main()
