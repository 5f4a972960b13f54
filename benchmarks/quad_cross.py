"""13D quadrotor: every controller against every disturbance, from states all runs call safe.

    .venv/bin/python benchmarks/quad_cross.py --runs vanilla=runs/quad_vanilla madr=runs/quad_madr \
        isaacs=runs/isaacs/quadrotor13d [--n 20000] [--dt 0.005] [--seed 0]

`madr evaluate safety` plays each run against its *own* disturbance from the
states *it* calls safe, so a conservative value (small claimed set) or a weak
own adversary both raise its safe rate. This script removes both effects:
the initial states are uniform in the sampling box with V > 0 under every
run (the intersection), and each controller meets every run's disturbance
(learned values: the optimal input from grad V at the remaining time-to-go;
ISAACS: its best actor's mean action). RK4 at dt for the horizon T; a
rollout is safe if min_t l > 0. Prints safe rates (%), overall and on the
high-speed subset (|v| >= 3 m/s, moving towards the pillar).
"""
from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", required=True, metavar="NAME=DIR")
    ap.add_argument("--n", type=int, default=20_000)
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import jax
    import jax.numpy as jnp
    import numpy as np

    from madr import policies as P
    from madr.simulate import simulate
    from madr.training import load_value

    runs = {}
    for item in args.runs:
        name, path = item.split("=", 1)
        runs[name] = load_value(path)
    system = next(iter(runs.values())).system
    T = system.horizon
    # states every run calls safe
    found, total, drawn = [], 0, 0
    for r in range(200):
        xs = system.sample_states(jax.random.fold_in(jax.random.PRNGKey(args.seed), r), 50_000)
        drawn += 50_000
        ok = np.ones(len(xs), bool)
        for tv in runs.values():
            ok &= np.asarray(tv.value(xs, jnp.full(len(xs), T))) > 0
        found.append(np.asarray(xs)[ok])
        total += ok.sum()
        if total >= args.n:
            break
    x0 = np.concatenate(found)[: args.n]
    v = x0[:, 7:10]
    fast = (np.linalg.norm(v, axis=1) >= 3.0) & (-(x0[:, 0] * v[:, 0] + x0[:, 1] * v[:, 1]) > 0)
    print(f"{system.name}: {len(x0):,} states with V > 0 under all of {', '.join(runs)} "
          f"({100 * total / drawn:.1f}% of the box); high-speed subset n = {fast.sum():,}; "
          f"RK4 dt {args.dt} s for {T:g} s; backend {jax.default_backend()}")
    ctrl = {k: P.value_player(tv, "evader", "remaining", T) for k, tv in runs.items()}
    dstb = {k: P.value_player(tv, "pursuer", "remaining", T) for k, tv in runs.items()}
    rows = {}
    t0 = time.perf_counter()
    for cu, pu in ctrl.items():
        for cd, pd in dstb.items():
            res = simulate(system, pu, pd, x0, T, args.dt, record=False)
            safe = res.ls.min(axis=0) > 0
            rows.setdefault(cu, {})[cd] = (100 * safe.mean(), 100 * safe[fast].mean())
    names = list(runs)
    print(f"\nsafe rate (%), rows controller, columns disturbance; in brackets the high-speed subset "
          f"({time.perf_counter() - t0:.0f} s)\n")
    print("| controller \\ disturbance | " + " | ".join(names) + " | worst |")
    print("|---|" + "---:|" * (len(names) + 1))
    for cu in names:
        cells = [f"{rows[cu][cd][0]:.2f} ({rows[cu][cd][1]:.2f})" for cd in names]
        worst = min(rows[cu][cd][0] for cd in names)
        print(f"| {cu} | " + " | ".join(cells) + f" | {worst:.2f} |")


if __name__ == "__main__":
    main()
