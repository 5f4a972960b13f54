"""How far a trained Dubins network's MPC labels lie from the grid value, by time-to-go and MPC horizon.

    .venv/bin/python benchmarks/label_horizon.py RUN_DIR [--horizons 10x0.05,30x0.1] [--starts 400]

The frontier found MADR's edge over vanilla largest at short times-to-go (tau = 0.6 s) and gone at
T = 3 s. Hypothesis: a rollout of H steps of dt seconds that ends before the game does adds the network's
own V_theta(x_H, tau - H dt) as cost to go, so a label at tau > H dt carries the network's error back to
it. This measures that directly, on one trained network and the same start states for every horizon.

Start states: uniform in the sampling box, kept where the evader is at least 1.5 m from every wall
(the grid game is wall-free; the evader cannot reach a wall within 3 s) and |V_DP(x, tau)| < 0.4 (the
near-boundary states the labels are for), ``--starts`` of them per tau. For each tau, horizon ``HxDT``
and perspective, the MPC (the run's samples and iterations unless ``--samples`` / ``--iterations`` say
otherwise, its temperature; opponent: the network's gradient at
``tau_opp`` = T, as at the end of training) labels each start once (no labels along the trajectory).
Printed per row: mean label - V_DP (positive: optimistic for the safe set), mean |label - V_DP|, and the
network's own mean V_theta - V_DP and |V_theta - V_DP| at the same states, with the seconds per
horizon. Machine: whatever runs it; the numbers do not depend on it (fixed seeds).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.label_bias import far_from_walls, grid_value  # noqa: E402

TAUS = (0.6, 1.2, 1.8, 2.4, 3.0)


def near_starts(system, grid, tau: float, n: int, seed: int):
    """``n`` states with the evader >= 1.5 m from the walls and |V_DP(x, tau)| < 0.4."""
    import jax

    keep, values, key = [], [], jax.random.PRNGKey(seed)
    while sum(len(k) for k in keep) < n:
        key, sub = jax.random.split(key)
        xs = np.asarray(system.sample_states(sub, 20_000))
        xs = xs[far_from_walls(xs)]
        v = grid_value(grid, xs, np.full(len(xs), tau))
        keep.append(xs[np.abs(v) < 0.4])
        values.append(v[np.abs(v) < 0.4])
    return np.concatenate(keep)[:n], np.concatenate(values)[:n]


def parse_horizons(text: str, ap) -> list[tuple[int, float]]:
    out = []
    for item in text.split(","):
        try:
            h, dt = item.split("x")
            out.append((int(h), float(dt)))
        except ValueError:
            ap.error(f"--horizons: {item!r} is not STEPSxDT (e.g. 10x0.05)")
        if out[-1][0] < 1 or out[-1][1] <= 0:
            ap.error(f"--horizons: {item!r} needs steps >= 1 and dt > 0")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--grid", default="runs/grid_dubins_101.npz")
    ap.add_argument("--horizons", default="10x0.05,30x0.1", help="comma list of STEPSxDT")
    ap.add_argument("--taus", default=",".join(map(str, TAUS)))
    ap.add_argument("--starts", type=int, default=400)
    ap.add_argument("--samples", type=int, help="MPC samples N (default: the run's)")
    ap.add_argument("--iterations", type=int, help="MPC iterations K (default: the run's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="path stem: also write the table as .md and the errors against tau as .png")
    args = ap.parse_args()
    horizons = parse_horizons(args.horizons, ap)
    taus = [float(t) for t in args.taus.split(",")]

    import jax
    import jax.numpy as jnp

    from madr.grid import GridSolution
    from madr.mpc import MPC
    from madr.training import load_value

    grid = GridSolution.load(args.grid)
    tv = load_value(args.run)
    system, m = tv.system, tv.config.mpc
    N = m.samples if args.samples is None else args.samples
    K = m.iterations if args.iterations is None else args.iterations
    if N < 2 or K < 1:
        ap.error(f"--samples / --iterations: need N >= 2 and K >= 1, got {N} and {K}")
    if not system.name.startswith("dubins6d"):
        ap.error(f"run: {args.run} is a {system.name} run; the grid comparison and the wall margin are dubins6d's")
    if args.starts < 1:
        ap.error(f"--starts: need at least 1, got {args.starts}")
    T = float(system.horizon)
    bad = [t for t in taus if not 0 < t <= T]
    if bad:
        ap.error(f"--taus: {bad} outside (0, T = {T:g}]")
    lines = [f"# {args.run} (step {tv.step}); N = {N}, K = {K}, opponent gradient at "
             f"tau = {T:g} s; {args.starts} near starts per tau, seed {args.seed}", "",
             "Regenerate: `.venv/bin/python benchmarks/label_horizon.py " + " ".join(sys.argv[1:]) + "`", "",
             "| tau s | H x dt | perspective | mean label - V_DP | mean abs | network V - V_DP | network abs |",
             "|---:|---|---|---:|---:|---:|---:|"]
    print("\n".join(lines), flush=True)
    rows = []
    starts = {t: near_starts(system, grid, t, args.starts, args.seed + i) for i, t in enumerate(taus)}
    net = {t: np.asarray(tv.value(xs, np.full(len(xs), t))) - v for t, (xs, v) in starts.items()}
    seconds = {}
    for H, dt in horizons:
        t0 = time.perf_counter()
        for p in ("control", "disturbance"):
            mpc = MPC(system, tv.model.value, perspective=p, objective=tv.config.objective, samples=N,
                      iterations=K, horizon_steps=H, dt=dt, integrator=m.integrator, mode=m.mode,
                      temperature=m.temperature, std_decay=m.std_decay, trajectory_labels=False)
            for i, t in enumerate(taus):
                xs, v = starts[t]
                tau0 = np.full(len(xs), round(t / dt) * dt, np.float32)
                lab = mpc.compiled_labels(tv.params, jax.random.PRNGKey(1000 * i + 7), jnp.asarray(xs, jnp.float32),
                                          jnp.asarray(tau0), jnp.asarray(T, jnp.float32))
                err = np.asarray(lab.values) - v
                rows.append((t, f"{H} x {dt:g}", p, err.mean()))
                lines.append(f"| {t:g} | {H} x {dt:g} | {p} | {err.mean():+.4f} | {np.abs(err).mean():.4f} | "
                             f"{net[t].mean():+.4f} | {np.abs(net[t]).mean():.4f} |")
                print(lines[-1], flush=True)
        seconds[f"{H} x {dt:g}"] = time.perf_counter() - t0
    lines += ["", "Seconds per horizon (both perspectives, all taus, with compilation): "
              + ", ".join(f"{k}: {s:.1f}" for k, s in seconds.items())]
    print(lines[-1])
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.with_suffix(".md").write_text("\n".join(lines) + "\n")
        figure(rows, {t: net[t].mean() for t in taus}, out.with_suffix(".png"))


def figure(rows, network: dict, path: Path) -> None:
    """Mean label - V_DP against tau, one line per horizon and perspective; the network's own bias dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for h in dict.fromkeys(r[1] for r in rows):
        for p, style in (("control", "-o"), ("disturbance", "-s")):
            pts = [(t, e) for t, hh, pp, e in rows if hh == h and pp == p]
            ax.plot(*zip(*pts), style, label=f"{p}, H x dt = {h} s")
    ax.plot(list(network), list(network.values()), "k--", label="network V - V_DP")
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_xlabel("time-to-go tau (s)")
    ax.set_ylabel("mean label - V_DP (near states)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
