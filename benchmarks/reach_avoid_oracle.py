"""The ceiling for labels on a reach-avoid grid game: the preset's network trained with *exact* grid values.

    .venv/bin/python benchmarks/reach_avoid_oracle.py run --system double_integrator_goal4d --grid-points 41 \\
        --budget hold --seeds 0 1 2 --modes pde+oracle oracle
    .venv/bin/python benchmarks/reach_avoid_oracle.py table

Issue 29 asks for a reach-avoid set IOU >= 0.98 against the grid. MADR's labels come from short MPC rollouts
that bootstrap on the network's own value, so they can only be as good as a perfect label. This trains the
preset's network (method ``vanilla``'s config: same architecture, steps, curriculum, collocation) with the
PDE loss plus mean |V - V_grid| on 2,048 uniform states per step at one stored grid time (``pde+oracle``:
the MPC loss's shape with perfect labels, weight 1), or with the labels alone (``oracle``: regression, no
PDE). ``pde`` is the vanilla step itself (``benchmarks/oracle_labels.py``'s ``train_one``). If ``pde+oracle``
is far above the stored vanilla and MADR records of the same preset, better labels can pay at this budget;
if not, the network and its steps are the limit; ``oracle`` says what the network can represent at all.

Scored as ``madr evaluate brt`` scores the stored runs: IOU of ``{V(x, T) > 0}`` with the grid's set on
``--samples`` uniform box samples (seed 0), and the same at every other stored grid time. Records go to
``benchmarks/results/reach_avoid_oracle.json`` keyed by ``system, objective, mode, budget, seed,
grid_points``; the labels are the grid's own values, so the IOU at label times is not an independent test
of generalisation: only of fit.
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
from benchmarks.harness import REPO, fmt, mean_std, provenance, store, subcommands  # noqa: E402
from benchmarks.harness.records import load_results  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "reach_avoid_oracle.json"
STORED = REPO / "benchmarks" / "results" / "reach_avoid.json"
IDENTITY = ("system", "objective", "mode", "budget", "seed", "grid_points")
MODES = ("pde", "pde+oracle", "oracle")


def run(args) -> None:
    import jax
    import jax.numpy as jnp

    from benchmarks.oracle_labels import train_one
    from madr.evaluate.brt import check_grid_matches, set_metrics
    from madr.grid import GridSolution, lifted_value
    from madr.systems.registry import make_system
    from madr.training.config import apply_overrides, load_preset, steps_overrides

    grid_file = REPO / "runs" / "reach_avoid" / f"{args.system}_grid{args.grid_points}.npz"
    grid = GridSolution.load(grid_file)
    budget = args.budget if not args.steps else f"{args.budget}-{args.steps}steps"
    for mode in args.modes:
        if mode not in MODES:
            sys.exit(f"--modes: each must be one of {', '.join(MODES)}; got {mode!r}")
    for seed in args.seeds:
        for mode in args.modes:
            base = load_preset(args.system, args.budget)
            over = {"method": "vanilla", "train.seed": seed}
            if args.steps:
                over = steps_overrides(base, "vanilla", args.steps, over)
            cfg = apply_overrides(base, over)
            system = make_system(cfg.system, **cfg.system_params)
            check_grid_matches(system, grid, cfg.objective)
            t0 = time.perf_counter()
            tick = lambda k: print(f"  {mode} seed {seed}: step {k}/{cfg.train.steps}, "
                                   f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            system, model, params, wall, loss = train_one(cfg, grid, mode, args.label_batch, system, tick)
            xs = jnp.asarray(system.sample_states(jax.random.PRNGKey(0), args.samples))
            by_tau = {}
            for i, tau in enumerate(np.asarray(grid.taus)):
                if i == 0:
                    continue
                vl = model.batch_value(params, xs, jnp.full(xs.shape[0], float(tau), jnp.float32))
                by_tau[f"{tau:.2f}"] = round(float(set_metrics(vl, lifted_value(grid, xs, i, system))["iou"]), 5)
            vl = model.batch_value(params, xs, jnp.full(xs.shape[0], float(grid.taus[-1]), jnp.float32))
            m = set_metrics(vl, lifted_value(grid, xs, -1, system))
            rec = {"system": args.system, "objective": cfg.objective, "mode": mode, "budget": budget,
                   "seed": seed, "grid_points": args.grid_points, "iou": m["iou"], "false_safe": m["false_safe"],
                   "false_unsafe": m["false_unsafe"], "learned_set_share": 1.0 - m["learned_unsafe_volume"],
                   "grid_set_share": 1.0 - m["grid_unsafe_volume"], "iou_by_tau": by_tau, "samples": args.samples,
                   "label_batch": args.label_batch, "steps": cfg.train.steps, "final_loss": loss,
                   "wall_s": round(wall, 1), "command": " ".join(["benchmarks/reach_avoid_oracle.py", *sys.argv[1:]]),
                   **provenance()}
            store(RESULTS, rec, IDENTITY)
            print({k: rec[k] for k in ("system", "mode", "budget", "seed", "iou", "learned_set_share", "wall_s")},
                  flush=True)


def table(_args=None) -> None:
    """Oracle modes beside the stored vanilla and MADR records of the same system, budget and grid."""
    rows = load_results(RESULTS)
    stored = load_results(STORED)
    keys = sorted({(r["system"], r["budget"], r["grid_points"]) for r in rows})
    print("| system | budget | grid | training | IOU mean ± sd | seeds | learned set, % of box |")
    print("|---|---|---:|---|---:|---:|---:|")
    for system, budget, points in keys:
        same = lambda r: r["system"] == system and r["budget"] == budget and r["grid_points"] == points
        groups = [(f"`{mode}` (grid labels)", [r for r in rows if same(r) and r["mode"] == mode]) for mode in MODES]
        groups += [(f"{method} (stored)", [r for r in stored if same(r) and r["method"] == method
                                           and r.get("iou") is not None]) for method in ("vanilla", "madr")]
        for name, rs in groups:
            if not rs:
                continue
            iou = np.array([r["iou"] for r in rs])
            share = np.array([r["learned_set_share"] for r in rs])
            print(f"| {system} | {budget} | {points} | {name} | {fmt(*mean_std(iou), 4)} | "
                  f"{', '.join(str(r['seed']) for r in sorted(rs, key=lambda r: r['seed']))} | "
                  f"{100 * share.mean():.2f} |")


def _run_arguments(p) -> None:
    p.add_argument("--system", required=True)
    p.add_argument("--grid-points", type=int, required=True, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--budget", default="hold", help="the preset (a reach_avoid.py budget)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--modes", nargs="+", default=["pde+oracle", "oracle"])
    p.add_argument("--steps", type=int, help="override the preset's steps, curriculum scaled alike (recorded as "
                   "budget <budget>-<steps>steps)")
    p.add_argument("--label-batch", type=int, default=2048)
    p.add_argument("--samples", type=int, default=200_000, help="uniform box samples for the IOU (seed 0)")


def main() -> None:
    subcommands(__doc__, {"run": (run, _run_arguments), "table": (table, None)})


if __name__ == "__main__":
    main()
