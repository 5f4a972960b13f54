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
`cross_play` is the same table as a function (`benchmarks/quad_seeds.py`).
"""
from __future__ import annotations

import argparse
import time


def common_safe_states(runs: dict, n: int, seed: int):
    """``n`` uniform box states with V(x, T) > 0 under every run; also the share of the box that is."""
    import jax.numpy as jnp
    import numpy as np

    from madr.evaluate.safety import positive_states

    system = next(iter(runs.values())).system
    T = lambda xs: jnp.full(len(xs), system.horizon)
    lowest = lambda xs: np.min(np.stack([np.asarray(tv.value(xs, T(xs))) for tv in runs.values()]), axis=0)
    x0, _, share = positive_states(system, lowest, n, seed, what="states every run calls safe")
    return x0, share


def high_speed(x0):
    """|v| >= 3 m/s and moving towards the pillar (the vertical axis through the origin)."""
    import numpy as np

    v = x0[:, 7:10]
    return (np.linalg.norm(v, axis=1) >= 3.0) & (-(x0[:, 0] * v[:, 0] + x0[:, 1] * v[:, 1]) > 0)


def cross_play(runs: dict, n: int = 20_000, dt: float = 0.005, seed: int = 0) -> dict:
    """Safe rates (%) of every run's controller against every run's disturbance.

    ``runs``: name -> loaded run (``load_value``), all of one game. Returns ``{"n", "n_fast",
    "box_share", "seconds", "rates": {controller: {disturbance: [overall %, high-speed %]}}}``.
    """
    from madr import policies as P
    from madr.simulate import simulate

    system = next(iter(runs.values())).system
    T = system.horizon
    x0, share = common_safe_states(runs, n, seed)
    fast = high_speed(x0)
    ctrl = {k: P.value_player(tv, "evader", "remaining", T) for k, tv in runs.items()}
    dstb = {k: P.value_player(tv, "pursuer", "remaining", T) for k, tv in runs.items()}
    rates: dict = {}
    t0 = time.perf_counter()
    for cu, pu in ctrl.items():
        for cd, pd in dstb.items():
            res = simulate(system, pu, pd, x0, T, dt, record=False)
            safe = res.ls.min(axis=0) > 0
            rates.setdefault(cu, {})[cd] = [float(100 * safe.mean()), float(100 * safe[fast].mean())]
    return {"n": int(len(x0)), "n_fast": int(fast.sum()), "box_share": float(share),
            "seconds": time.perf_counter() - t0, "rates": rates}


def markdown(rates: dict) -> str:
    names = list(rates)
    lines = ["| controller \\ disturbance | " + " | ".join(names) + " | worst |", "|---|" + "---:|" * (len(names) + 1)]
    for cu in names:
        cells = [f"{rates[cu][cd][0]:.2f} ({rates[cu][cd][1]:.2f})" for cd in names]
        lines.append(f"| {cu} | " + " | ".join(cells) + f" | {min(rates[cu][cd][0] for cd in names):.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", required=True, metavar="NAME=DIR")
    ap.add_argument("--n", type=int, default=20_000)
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import jax

    from madr.training import load_value

    runs = {}
    for item in args.runs:
        name, path = item.split("=", 1)
        runs[name] = load_value(path)
    system = next(iter(runs.values())).system
    out = cross_play(runs, args.n, args.dt, args.seed)
    print(f"{system.name}: {out['n']:,} states with V > 0 under all of {', '.join(runs)} "
          f"({100 * out['box_share']:.1f}% of the box); high-speed subset n = {out['n_fast']:,}; "
          f"RK4 dt {args.dt} s for {system.horizon:g} s; backend {jax.default_backend()}")
    print(f"\nsafe rate (%), rows controller, columns disturbance; in brackets the high-speed subset "
          f"({out['seconds']:.0f} s)\n")
    print(markdown(out["rates"]))


if __name__ == "__main__":
    main()
