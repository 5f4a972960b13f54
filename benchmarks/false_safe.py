"""Where a certified set is wrong: the certified false-safe states of one run against whole-box grid truth.

    .venv/bin/python benchmarks/false_safe.py runs/certified/dubins6d_nowalls-madr-s1-refined-outcome \
        --grid runs/grid_dubins6d_101.npz --delta 0.0

Draws ``--n`` uniform box samples (seed ``--seed``), keeps those with ``V(x, T) >= delta`` and ``V_grid(x, T) <= 0``
(certified but truly unsafe), prints the quantiles of ``V_grid`` and ``V`` there, and plays the value's own
controller from each against the value's own ``d*`` and against the grid's ``d*`` (RK4, dt 0.05 s, T s): the
share that fails tells whether the certificate's closed loop could have found them (value ``d*``) and whether
they are truly unsafe (grid ``d*``, up to the grid's resolution).
"""
from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--grid", required=True)
    ap.add_argument("--delta", type=float, required=True, help="the certificate's level (verify.json: delta)")
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=777)
    args = ap.parse_args()

    from madr import load_value
    from madr import policies as P
    from madr.grid import GridSolution, lifted_value
    from madr.rollout import rollout_payoff

    trained = load_value(args.run)
    system = trained.system
    grid = GridSolution.load(args.grid)
    tau = float(system.horizon)
    k = grid.tau_index(tau)
    xs = np.asarray(system.sample_states(jax.random.PRNGKey(args.seed), args.n))
    at_T = jax.jit(lambda x: trained.value(x, jnp.full(x.shape[0], tau, jnp.float32)))
    v = np.concatenate([np.asarray(at_T(jnp.asarray(xs[i:i + 50_000]))) for i in range(0, len(xs), 50_000)])
    inside = grid.inside(np.asarray(jax.vmap(system.reduction().lift)(jnp.asarray(xs)))) if system.reduction() else \
        np.ones(len(xs), bool)
    vg = np.asarray(lifted_value(grid, xs, k, system=system))
    fs = (v >= args.delta) & (vg <= 0) & inside
    out = {"run": args.run, "n": args.n, "seed": args.seed, "delta": args.delta, "inside_grid": int(inside.sum()),
           "false_safe": int(fs.sum()), "false_safe_share_of_inside": float(fs.sum() / inside.sum())}
    if fs.any():
        q = [0, 0.1, 0.5, 0.9, 1]
        out["v_grid_quantiles"] = [round(float(a), 5) for a in np.quantile(vg[fs], q)]
        out["v_quantiles"] = [round(float(a), 5) for a in np.quantile(v[fs], q)]
        x0 = jnp.asarray(xs[fs])
        u = P.value_player(trained, "evader", "remaining", tau)
        for name, d in (("value_d", P.value_player(trained, "pursuer", "remaining", tau)),
                        ("grid_d", P.grid_player(system, grid, "pursuer", tau_index=k))):
            pay = np.asarray(rollout_payoff(system, u, d, tau, 0.05)(x0))
            out[f"fail_share_vs_{name}"] = float(np.mean(pay <= 0))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
