"""Reach-avoid games with grid truth (issue 29): learned sets against the grid and closed-loop success.

``grid`` solves a system's reach-avoid grid once (``runs/reach_avoid/<system>_grid<points>.npz``); ``run``
trains (or resumes, or reuses) ``runs/reach_avoid/<system>-<method>-<budget>-s<seed>`` with the preset
``budget`` and evaluates it against that grid: ``madr evaluate brt`` (IOU of ``{V > 0}`` with ``{V_grid > 0}``
on uniform box samples) and ``madr evaluate safety --grid`` (the value's own controller against its own
worst-case disturbance from states both the value and the grid call reach-avoid-able; success = the
target entered with ``l > 0`` up to then). Each (system, method, budget, seed) becomes one record of
``benchmarks/results/reach_avoid.json`` with the keys ``system, method, objective, budget, seed, iou,
closed_loop_success, wall_s`` (training) plus the set errors, the closed loop's count and settings, the
commands and the machine. Where no grid exists (``--grid-points 0``, e.g. ``quadrotor13d_goal``) ``iou`` is
null, the closed loop starts from ``V > 0``, ``--mpc-n`` adds rollouts against the online adversarial MPC
(``closed_loop_success_mpc``) and ``--verify`` the certificate at epsilon 1e-3, beta 1e-10 against the
value's own adversary (``certified_share``, ``delta``, ``k``, ``n``, ...). ``table`` prints mean +- standard
deviation over seeds, MADR minus vanilla with its standard error, and the certificates.

    .venv/bin/python benchmarks/reach_avoid.py grid --system dubins_goal3d --points 101
    .venv/bin/python benchmarks/reach_avoid.py run --system dubins_goal3d --grid-points 101 --seeds 0 1 2
    .venv/bin/python benchmarks/reach_avoid.py run --system quadrotor13d_goal --grid-points 0 --mpc-n 500 --verify \\
        --verify-n 25000
    .venv/bin/python benchmarks/reach_avoid.py run --system double_integrator_goal4d --grid-points 41 --methods madr \\
        --set model.project=true --variant project
    .venv/bin/python benchmarks/reach_avoid.py projection --system double_integrator_goal4d --grid-points 41
    .venv/bin/python benchmarks/reach_avoid.py converge --system dubins_goal3d --points 101 151
    .venv/bin/python benchmarks/reach_avoid.py converge-plot --system double_integrator_goal4d
    .venv/bin/python benchmarks/reach_avoid.py converge-table --system double_integrator_goal4d
    .venv/bin/python benchmarks/reach_avoid.py refine --system quadrotor13d_goal --grid-points 0 --methods madr \
        --budgets warm --mpc-n 500 --verify --verify-n 25000 [--no-mpc-labels]
    .venv/bin/python benchmarks/reach_avoid.py certificate-spread --system quadrotor13d_goal --grid-points 0 \
        --methods madr --budgets warm+refined --verify-n 25000 --verify-seeds 101 102 103
    .venv/bin/python benchmarks/reach_avoid.py table
    .venv/bin/python benchmarks/reach_avoid.py plot

``run --set FIELD=VALUE --variant NAME`` trains the preset with overrides (recorded as budget ``PRESET+NAME``, the
overrides under ``overrides``). ``projection`` reads stored runs raw and with ``model.project`` applied after
training, ``true`` and ``read`` (``benchmarks/results/reach_avoid_projection.json``: bound violations, IOU and
closed loop of each reading).

``certificate-spread`` certifies stored runs again from fresh draws (``madr verify --seed S`` for each
``--verify-seeds``; ``benchmarks/results/reach_avoid_certificate_spread.json``): how much of a certified share is
the value and how much the draw.

``converge`` asks whether the grid is the truth at the IOU the issue asks for: each coarser grid's set against the
finest grid's on the same uniform samples, and every stored run of the system against the coarsest and the
finest (``benchmarks/results/reach_avoid_grid_convergence.json``). ``plot`` draws the grid games' records
(``benchmarks/results/reach_avoid.png``): IOU and closed-loop success by budget, each seed a dot, the mean a dash,
the issue's marks (IOU 0.98, 99%) dashed. ``converge-plot`` draws a system's convergence records
(``benchmarks/results/reach_avoid_grid_convergence_<system>.png``): the grid's set against its points per
dimension, and each stored run's IOU against each grid it was scored with.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness import MADR, REPO, provenance, sh, store, subcommands  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "reach_avoid.json"
CONVERGENCE = REPO / "benchmarks" / "results" / "reach_avoid_grid_convergence.json"
ROOT = REPO / "runs" / "reach_avoid"
IDENTITY = ("system", "method", "objective", "budget", "seed", "grid_points")
GRID_SYSTEMS = "dubins_goal3d or double_integrator_goal4d (the games with a grid)"
RUN_SYSTEMS = "dubins_goal3d, double_integrator_goal4d, or quadrotor13d_goal with --grid-points 0"
EPSILON, BETA = "1e-3", "1e-10"  # the certificate's levels (--verify), as madr verify is given them
TRUTH_KEYS = ("exact", "n", "seed", "band", "true_safe_share", "certified_share", "certified_recovery",
              "certified_boundary_recovery", "certified_false_safe", "uncorrected_false_safe")  # of madr.evaluate.truth


def grid_path(system: str, points: int) -> Path:
    return ROOT / f"{system}_grid{points}.npz"


def grid(args) -> None:
    path = grid_path(args.system, args.points)
    if path.exists():
        print(f"{path} exists; reusing it")
        return
    ROOT.mkdir(parents=True, exist_ok=True)
    print(sh([MADR, "grid", args.system, "--objective", "reach_avoid", "--grid", str(args.points), "--out", str(path),
              "--no-progress"]).stdout.strip())


def closed_loop_fields(c: dict) -> dict:
    """A record's closed-loop keys from ``madr evaluate safety``'s result ``c`` (the value's ``u*`` against its
    own ``d*``)."""
    return dict(closed_loop_success=c["success_rate"], closed_loop_n=c["n"], closed_loop_dt=c["dt"],
                closed_loop_starts=c["starts"], closed_loop_nonfinite=c["nonfinite"], closed_loop_adversary="value",
                value_set_share=c["claimed_safe_fraction"], closed_loop_inside=c.get("inside_margins"),
                closed_loop_failed_failure_set_first=c.get("failed_failure_set_first"),
                closed_loop_failed_target_not_reached=c.get("failed_target_not_reached"),
                closed_loop_left_domain=c.get("left_domain"),
                closed_loop_success_in_domain=c.get("success_rate_in_domain"))


def checked_grid(args) -> Path | None:
    """The grid ``--grid-points`` names (None for 0: no grid); exits with a line naming the command if missing."""
    g = grid_path(args.system, args.grid_points) if args.grid_points else None
    if g is not None and not g.exists():
        sys.exit(f"{g} is missing: run `reach_avoid.py grid --system {args.system} --points {args.grid_points}`")
    return g


def each_run(args):
    """``(budget, seed, method)`` of every run the arguments name, in the order they are trained."""
    for budget in args.budgets.split(","):
        for seed in args.seeds:
            for method in args.methods.split(","):
                yield budget, seed, method


def evaluate_run(args, run_dir: Path, rec: dict, commands: list, g: Path | None, seed: int,
                 verify_seed: int | None) -> None:
    """Add to ``rec`` (and the commands run to ``commands``) the run's IOU against grid ``g`` (if any), its closed
    loop against its own ``d*`` (``--n``, ``--dt``), against the MPC adversary (``--mpc-n``) and its certificate
    (``--verify``; ``verify_seed`` None: ``madr verify``'s default, a refined run's fresh seed)."""
    on_grid = [] if g is None else ["--grid", str(g)]
    if g is not None:
        brt = [MADR, "evaluate", "brt", str(run_dir), *on_grid, "--samples", str(args.samples), "--json"]
        b = json.loads(sh(brt).stdout)
        commands.append(brt)
        rec.update(iou=b["iou"], false_safe=b["false_safe"], false_unsafe=b["false_unsafe"],
                   grid_set_share=1.0 - b["grid_unsafe_volume"],
                   learned_set_share=1.0 - b["learned_unsafe_volume"], brt_samples=b["resolution"])
    loop = [MADR, "evaluate", "safety", str(run_dir), *on_grid, "--n", str(args.n), "--dt",
            str(args.dt), "--seed", str(seed), "--json"]
    c = json.loads(sh(loop).stdout)
    commands.append(loop)
    rec.update(closed_loop_fields(c))
    if args.mpc_n:  # the closed loop against the online adversarial MPC (the stronger adversary)
        loop_mpc = [MADR, "evaluate", "safety", str(run_dir), "--n", str(args.mpc_n), "--dt",
                    str(args.mpc_dt), "--disturbance", "mpc", "--seed", str(seed), "--json"]
        cm = json.loads(sh(loop_mpc).stdout)
        commands.append(loop_mpc)
        rec.update(closed_loop_success_mpc=cm["success_rate"], closed_loop_mpc_n=cm["n"],
                   closed_loop_mpc_dt=cm["dt"])
    if args.verify:  # the certificate at epsilon 1e-3, beta 1e-10 against the value adversary
        fields, ver = certificate(args, run_dir, verify_seed, run_dir / "verify", g)
        commands.append(ver)
        rec.update(fields)


def certificate(args, run_dir: Path, verify_seed: int | None, out: Path, g: Path | None) -> tuple[dict, list]:
    """``madr verify`` of ``run_dir`` at epsilon 1e-3, beta 1e-10 against the value adversary, ``--verify-n``
    draws, seed ``verify_seed`` (None: its default), written to ``out`` and scored against grid ``g`` (if any):
    a record's certificate keys and the command. A level set too small to draw the test from is recorded as
    ``certified: false`` with the refusal (nothing is certified); any other failure ends the script."""
    ver = [MADR, "verify", str(run_dir), "--epsilon", EPSILON, "--beta", BETA, "--n",
           str(args.verify_n), *([] if verify_seed is None else ["--seed", str(verify_seed)]),
           *([] if g is None else ["--grid", str(g), "--truth-samples", str(args.samples)]),
           "--no-progress", "--json", "--out", str(out)]
    res = subprocess.run(ver, cwd=REPO, capture_output=True, text=True)
    print("$", " ".join(ver), flush=True)
    if res.returncode == 2 and "level set is too small" in res.stderr:  # the certified set is empty
        return dict(certified=False, epsilon=float(EPSILON), beta=float(BETA), certified_share=None,
                    certificate_refused=res.stderr.strip(), adversary="value", controller="gradient"), ver
    if res.returncode not in (0, 1):  # 1: not certified, still a result
        sys.exit(f"failed ({res.returncode}): {' '.join(ver)}\n{res.stderr[-2000:]}")
    v = json.loads(res.stdout)  # certified_share only where certified; tested_share: the box above the last level
    fields = dict(certified=v["certified"], epsilon=v["epsilon"], beta=v["beta"], delta=v["delta"], k=v["k"],
                  n=v["n"], epsilon_hat=v["epsilon_hat"],
                  certified_share=v["certified_volume"] if v["certified"] else None,
                  tested_share=v["certified_volume"], uncorrected_share=v["uncorrected_volume"],
                  adversary=v["adversary"], controller=v["policy"], certificate_event=v["event"], verify_seed=v["seed"], attempts_used=len(v["attempts"]))
    if "truth" in v:  # the certified set against the grid: certified but not reach-avoid-able
        fields["certificate_truth"] = {k: v["truth"][k] for k in TRUTH_KEYS}
    return fields, ver


def run(args) -> None:
    if bool(args.set) != bool(args.variant):
        sys.exit("--set and --variant go together: name the overrides (the budget is recorded as PRESET+VARIANT)")
    g = checked_grid(args)
    for budget, seed, method in each_run(args):
        label = budget if not args.steps else f"{budget}-{args.steps}steps"  # e.g. a compute-matched run
        label += f"+{args.variant}" if args.variant else ""  # the preset with --set overrides
        run_dir = ROOT / f"{args.system}-{method}-{label}-s{seed}"
        train = [MADR, "train", args.system, "--method", method, "--preset", budget, "--seed", str(seed),
                 "--out", str(run_dir), "--no-progress"] + (["--steps", str(args.steps)] if args.steps else [])
        for override in args.set:
            train += ["--set", override]
        if run_dir.exists():
            train.append("--resume")
        sh(train)
        commands = [train]
        rec = {"system": args.system, "method": method, "objective": "reach_avoid", "budget": label,
               "seed": seed, "grid_points": args.grid_points, "iou": None}
        if args.set:
            rec["overrides"] = list(args.set)
        evaluate_run(args, run_dir, rec, commands, g, seed, verify_seed=seed + 1000)
        summary = json.loads((run_dir / "summary.json").read_text())
        rec.update(wall_s=summary.get("wall_s"), commands=[" ".join(x) for x in commands],
                   **provenance())
        store(RESULTS, rec, IDENTITY)
        print({k: rec[k] for k in ("system", "method", "budget", "seed", "iou", "closed_loop_success",
                                   "wall_s")}, flush=True)
    table(args)


REFINED = "+refined"  # a refined run's budget: its source's with this suffix
NO_MPC = "-nompc"  # ... and this one where `madr refine --no-mpc-labels` made no MPC labels for it


def run_path(system: str, method: str, budget: str, seed: int) -> Path:
    """A stored run's directory from its record's budget (``B+refined[-nompc]``: ``<B's run>-refined[-nompc]``)."""
    base, refined, rest = budget.partition(REFINED)
    return ROOT / (f"{system}-{method}-{base}-s{seed}" + (f"-refined{rest}" if refined else ""))


def refine(args) -> None:
    """Refine each stored run of ``--budgets`` (``madr refine``, outcome labels by default, delta chosen for the
    certificate's ``--verify-n``) into ``<run>-refined`` and evaluate the refined value as ``run`` evaluates a
    run; one record each, its budget the source's with ``+refined`` (``+refined-nompc`` with
    ``--no-mpc-labels``: an ``mpc`` / ``madr`` value refined without its MPC labels, in ``<run>-refined-nompc``),
    the refinement's rounds beside it."""
    if args.set or args.variant or args.steps:
        sys.exit("refine takes stored runs by their budget as recorded (e.g. --budgets "
                 "warm_refresh+search100x10_steps24k); --set, --variant and --steps belong to run")
    if not args.mpc_labels and "vanilla" in args.methods.split(","):
        sys.exit("--no-mpc-labels: vanilla makes no MPC labels (its +refined records are refined that way already)")
    g = checked_grid(args)
    for budget, seed, method in each_run(args):
        source = run_path(args.system, method, budget, seed)
        if not (source / "summary.json").is_file():
            sys.exit(f"{source} holds no finished run: train it with `reach_avoid.py run` first")
        suffix = REFINED + ("" if args.mpc_labels else NO_MPC)
        out = run_path(args.system, method, budget + suffix, seed)
        ref = [MADR, "refine", str(source), "--out", str(out), "--epsilon", EPSILON, "--beta", BETA,
               "--n", str(args.verify_n), "--labels", args.labels, "--rounds", str(args.rounds),
               "--steps-per-round", str(args.steps_per_round), "--calibration", str(args.calibration),
               "--min-gain", str(args.min_gain), "--patience", str(args.patience), "--no-progress",
               "--json"] + ([] if args.mpc_labels else ["--no-mpc-labels"]) + (
               ["--resume"] if out.exists() else []) + (
               [] if g is None else ["--grid", str(g), "--truth-samples", str(args.samples)])
        state = json.loads(sh(ref).stdout)
        commands = [ref]
        rec = {"system": args.system, "method": method, "objective": "reach_avoid",
               "budget": budget + suffix, "seed": seed, "grid_points": args.grid_points, "iou": None,
               "refined_from": source.name,
               "refine": {"settings": {k: state["settings"][k] for k in (
                              "labels", "mpc_labels", "rounds", "steps_per_round", "calibration", "min_gain",
                              "patience", "epsilon", "beta", "n", "policy", "adversary", "dt", "pool", "pool_share", "lr")},
                          "stop_reason": state["stop_reason"], "selected_round": state["selected_round"],
                          "rounds": [{**{k: h[k] for k in ("round", "step", "delta", "k", "n_calibration",
                                                           "certified_share", "uncorrected_share")},
                                      **({"truth": h["truth"]} if "truth" in h else {})}
                                     for h in state["history"]]}}
        evaluate_run(args, out, rec, commands, g, seed, verify_seed=None)
        summary = json.loads((out / "summary.json").read_text())
        rec.update(wall_s=summary.get("wall_s"), refine_wall_s=summary.get("refine_wall_s"),
                   commands=[" ".join(x) for x in commands], **provenance())
        store(RESULTS, rec, IDENTITY)
        print({k: rec.get(k) for k in ("system", "method", "budget", "seed", "certified_share",
                                       "closed_loop_success", "closed_loop_success_mpc", "wall_s")},
              flush=True)
    table(args)


SPREAD = REPO / "benchmarks" / "results" / "reach_avoid_certificate_spread.json"
SPREAD_IDENTITY = ("system", "method", "budget", "seed", "verify_seed")


def certificate_spread(args) -> None:
    """The same value certified again from fresh draws: ``madr verify`` of each stored run of ``--budgets``
    (budgets as recorded, e.g. ``warm+refined``) at every ``--verify-seeds`` (``RUN/verify-seed<S>``), one
    record each in ``benchmarks/results/reach_avoid_certificate_spread.json``. A certificate's level comes from the
    few failing draws with the largest values, so a small set's certified share can move between draws of one
    value as much as between values; these records say how much."""
    g = checked_grid(args)
    for budget, seed, method in each_run(args):
        d = run_path(args.system, method, budget, seed)
        if not (d / "summary.json").is_file():
            sys.exit(f"{d} holds no finished run: make it with `reach_avoid.py run` or `refine` first")
        for vs in args.verify_seeds:
            fields, ver = certificate(args, d, vs, d / f"verify-seed{vs}", g)
            rec = {"system": args.system, "method": method, "budget": budget, "seed": seed, "verify_seed": vs,
                   "grid_points": args.grid_points, **fields, "command": " ".join(ver), **provenance()}
            store(SPREAD, rec, SPREAD_IDENTITY)
    certificate_spread_table(args)


def certificate_spread_table(args=None) -> list[str]:
    """Per stored run, its certified shares (% of the box) over the verify seeds (a refusal: nothing certified,
    counted 0); per (system, method, budget), the mean over runs and draws, the spread of one run's draws (mean of
    the runs' standard deviations) and of the runs' means (their standard deviation)."""
    from benchmarks.harness import load_results

    recs = load_results(SPREAD)
    share = lambda r: 100 * r["certified_share"] if r["certified"] else 0.0
    cell = lambda r: f"{share(r):.4f}" if r["certified"] else (
        "refused" if "certificate_refused" in r else "not certified")
    runs: dict = {}
    for r in recs:
        runs.setdefault((r["system"], r["method"], r["budget"]), {}).setdefault(r["seed"], []).append(r)
    lines = ["| system | method | budget | seed | certified % of the box, by verify seed | delta | attempts |",
             "|---|---|---|---:|---|---|---|"]
    summary = ["| system | method | budget | runs x draws | certified % of the box | sd of one run's draws | "
               "sd of the runs' means |", "|---|---|---|---|---:|---:|---:|"]
    for (system, method, budget), by_seed in sorted(runs.items()):
        means, sds = [], []
        for seed, rs in sorted(by_seed.items()):
            rs = sorted(rs, key=lambda r: r["verify_seed"])
            cells = ", ".join(f"{cell(r)} (s{r['verify_seed']})" for r in rs)
            deltas = ", ".join("-" if r.get("delta") is None else f"{r['delta']:.3g}" for r in rs)
            lines.append(f"| {system} | {method} | {budget} | {seed} | {cells} | {deltas} | "
                         f"{', '.join(str(r.get('attempts_used', '-')) for r in rs)} |")
            v = np.array([share(r) for r in rs])
            means.append(v.mean())
            sds.append(v.std(ddof=1) if len(v) > 1 else np.nan)
        n_draws = sum(len(rs) for rs in by_seed.values())
        summary.append(f"| {system} | {method} | {budget} | {len(by_seed)} x {n_draws / len(by_seed):g} | "
                       f"{np.mean(means):.4f} | {np.nanmean(sds):.4f} | "
                       f"{np.std(means, ddof=1) if len(means) > 1 else float('nan'):.4f} |")
    out = ["Certificates drawn again (epsilon 1e-3, beta 1e-10; a refusal counts 0):", *lines, "", *summary]
    print("\n".join(out))
    return out


def _spread_arguments(p) -> None:
    _run_arguments(p)
    p.add_argument("--verify-seeds", type=int, nargs="+", default=[101, 102, 103],
                   help="madr verify --seed of each certificate (fresh draws; a refined run refuses its own)")


def _refine_arguments(p) -> None:
    _run_arguments(p)
    p.add_argument("--labels", default="outcome", help="madr refine --labels (default outcome)")
    p.add_argument("--no-mpc-labels", dest="mpc_labels", action="store_false", help="madr refine --no-mpc-labels "
                   "(records' budget +refined-nompc)")
    p.add_argument("--rounds", type=int, default=6, help="madr refine --rounds (default 6)")
    p.add_argument("--steps-per-round", type=int, default=500, help="madr refine --steps-per-round (default 500)")
    p.add_argument("--calibration", type=int, default=20_000, help="madr refine --calibration (default 20,000)")
    p.add_argument("--min-gain", type=float, default=0.002, help="madr refine --min-gain: growth of the certified "
                   "share, as a share of the box, that counts (default 0.002; a set of 0.1%% of the box needs less)")
    p.add_argument("--patience", type=int, default=2, help="madr refine --patience (default 2)")


PROJECTION = REPO / "benchmarks" / "results" / "reach_avoid_projection.json"


def projection(args) -> None:
    """Each stored run of ``--budget`` (and ``--seeds``) on the system's grid, read raw and with ``model.project``
    applied after training, ``true`` (value and controllers projected) and ``read`` (the value projected, the
    controllers the raw network's): how often the raw value breaks its bounds ``min(h, l) <= V <= l``, and IOU and
    closed-loop success of each reading, on the samples and starts of ``evaluate brt`` / ``evaluate safety``
    (their seeds and sizes). The training is the stored one; only the value it is read as changes."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from madr.evaluate.brt import brt_metrics
    from madr.evaluate.safety import safety_metrics
    from madr.grid import GridSolution
    from madr.objectives import get_objective
    from madr.training import load_value

    grid_file = grid_path(args.system, args.grid_points)
    if not grid_file.exists():
        sys.exit(f"{grid_file} is missing: run `reach_avoid.py grid --system {args.system} --points {args.grid_points}`")
    sol = GridSolution.load(grid_file)
    for method in args.methods.split(","):
        for seed in args.seeds:
            run_dir = ROOT / f"{args.system}-{method}-{args.budget}-s{seed}"
            if not run_dir.exists():
                sys.exit(f"{run_dir} is missing: run `reach_avoid.py run --system {args.system} --budgets "
                         f"{args.budget} --methods {method} --seeds {seed}` first")
            raw = load_value(run_dir)
            if raw.model.project:
                sys.exit(f"{run_dir} was trained with model.project: its raw reading is not stored")
            projected = dataclasses.replace(raw, model=dataclasses.replace(raw.model, project=True))
            read = dataclasses.replace(raw, model=dataclasses.replace(raw.model, project="read"))
            xs = raw.system.sample_states(jax.random.PRNGKey(0), args.samples)  # evaluate brt's, without a slice
            taus = jnp.full(xs.shape[0], raw.system.horizon, jnp.float32)
            objective = get_objective(raw.config.objective)
            l, h = (np.asarray(a) for a in jax.vmap(lambda x: objective.margins(raw.system, x))(xs))
            v, vp = (np.asarray(t.value(xs, taus)) for t in (raw, projected))
            rec = {"system": args.system, "method": method, "budget": args.budget, "seed": seed,
                   "grid_points": args.grid_points, "objective": raw.config.objective, "samples": args.samples,
                   "above_l": float(np.mean(v > l)), "below_min_h_l": float(np.mean(v < np.minimum(h, l))),
                   "sign_changed": float(np.mean((v > 0) != (vp > 0)))}
            for name, trained in (("raw", raw), ("projected", projected), ("read", read)):
                b = brt_metrics(trained, sol, n_samples=args.samples)
                c = safety_metrics(trained, n=args.n, seed=seed, dt=args.dt, grid=sol)
                rec.update({f"iou_{name}": b["iou"], f"false_safe_{name}": b["false_safe"],
                            f"false_unsafe_{name}": b["false_unsafe"],
                            f"closed_loop_success_{name}": c["success_rate"]})
            rec.update(closed_loop_n=args.n, closed_loop_dt=args.dt,
                       command=f".venv/bin/python benchmarks/reach_avoid.py projection --system {args.system} "
                               f"--grid-points {args.grid_points} --budget {args.budget} --methods {method} "
                               f"--seeds {seed} --samples {args.samples} --n {args.n} --dt {args.dt}", **provenance())
            store(PROJECTION, rec, ("system", "method", "budget", "seed", "grid_points"))
            print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in rec.items()
                   if k not in ("machine", "commit", "jax")}, flush=True)


def _projection_arguments(p) -> None:
    p.add_argument("--system", required=True, help=GRID_SYSTEMS)
    p.add_argument("--grid-points", type=int, default=101, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--methods", default="vanilla,madr", help="comma list of the methods whose runs to read")
    p.add_argument("--budget", default="quick", help="the stored runs' budget (a preset, or PRESET+VARIANT)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="the runs' training seeds")
    p.add_argument("--samples", type=int, default=200_000, help="uniform box samples for the IOU")
    p.add_argument("--n", type=int, default=5000, help="closed-loop rollouts")
    p.add_argument("--dt", type=float, default=0.01, help="closed-loop time step [s]")


def converge(args) -> None:
    """How far the grid truth itself is from a finer grid's, and each stored run against both."""
    import jax

    from madr.evaluate.brt import check_grid_matches, set_metrics
    from madr.grid import GridSolution, lifted_value
    from madr.systems import make_system

    points = sorted(args.points)
    for p in points:
        grid(argparse.Namespace(system=args.system, points=p))
    system = make_system(args.system)
    grids = {p: GridSolution.load(grid_path(args.system, p)) for p in points}
    for g in grids.values():
        check_grid_matches(system, g, "reach_avoid")  # one game, or refused
    xs = np.asarray(system.sample_states(jax.random.PRNGKey(0), args.samples))  # evaluate brt's samples (seed 0)
    values = {p: lifted_value(g, xs, -1, system) for p, g in grids.items()}
    finest = points[-1]

    def row(compared: str, reference: int, m: dict, **extra) -> dict:
        return {"system": args.system, "objective": "reach_avoid", "compared": compared, **extra,
                "reference": f"grid{reference}", "iou": m["iou"], "false_safe": m["false_safe"],
                "false_unsafe": m["false_unsafe"], "set_share": 1.0 - m["learned_unsafe_volume"],
                "reference_set_share": 1.0 - m["grid_unsafe_volume"], "samples": args.samples, "seed": 0}

    rows = [row(f"grid{p}", finest, set_metrics(values[p], values[finest])) for p in points[:-1]]
    for rec in json.loads(RESULTS.read_text()):
        run_dir = ROOT / f"{args.system}-{rec['method']}-{rec['budget']}-s{rec['seed']}"
        if rec["system"] != args.system or rec.get("iou") is None or not run_dir.exists():
            continue
        for p in (points[0], finest):
            cmd = [MADR, "evaluate", "brt", str(run_dir), "--grid", str(grid_path(args.system, p)), "--samples",
                   str(args.samples), "--json"]
            rows.append(row(run_dir.name, p, json.loads(sh(cmd).stdout), method=rec["method"], budget=rec["budget"],
                            run_seed=rec["seed"], command=" ".join(cmd)))
    made = provenance()
    for r in rows:
        r.update(made)
        store(CONVERGENCE, r, ("system", "objective", "compared", "reference", "samples"))
    print("| compared | reference | IOU | false safe % | false unsafe % | set % | reference set % |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['compared']} | {r['reference']} | {r['iou']:.4f} | {100 * r['false_safe']:.2f} | "
              f"{100 * r['false_unsafe']:.2f} | {100 * r['set_share']:.2f} | {100 * r['reference_set_share']:.2f} |")


def same_but_mpc(system: str, a: str, b: str) -> bool:
    """Presets ``a`` and ``b`` of ``system`` give one vanilla run: their configs differ at most in ``mpc:`` (two
    refined budgets: their sources do, and the refinements alike are the records' to say)."""
    import dataclasses

    from madr.training.config import load_preset

    if a.endswith(REFINED) and b.endswith(REFINED):
        a, b = a.removesuffix(REFINED), b.removesuffix(REFINED)

    try:
        ca, cb = (dataclasses.asdict(load_preset(system, p)) for p in (a, b))
    except (ValueError, FileNotFoundError):  # a budget that is no preset (e.g. a compute-matched run)
        return False
    return {k: v for k, v in ca.items() if k != "mpc"} == {k: v for k, v in cb.items() if k != "mpc"}


def vanilla_stand_in(system: str, budget: str, with_vanilla) -> str | None:
    """The first budget of ``with_vanilla`` (budgets that have vanilla runs) other than ``budget`` whose preset
    differs from ``budget``'s only in ``mpc:``: its vanilla runs are ``budget``'s (vanilla reads no labels)."""
    return next((b for b in with_vanilla if b != budget and same_but_mpc(system, b, budget)), None)


def _difference(a, b, name: str, digits: int) -> str:
    """``name = mean(a) - mean(b) (SE s)``, the standard error of a difference of independent means."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size) if min(a.size, b.size) > 1 else float("nan")
    return f"{name} = {a.mean() - b.mean():+.{digits}f} (SE {se:.{digits}f})"


def table(_args=None) -> None:
    records = json.loads(RESULTS.read_text()) if RESULTS.exists() else []
    groups: dict = {}
    for r in records:
        groups.setdefault((r["system"], r["budget"], r["grid_points"]), {}).setdefault(r["method"], []).append(r)
    sd = lambda a, digits=4: f" +- {np.std(a, ddof=1):.{digits}f}" if len(a) > 1 else " (1 seed)"
    print("| system | budget | method | seeds | IOU vs grid | closed-loop success | from V_grid > 0.05 | train s |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    diffs = []
    for (system, budget, points), by_method in sorted(groups.items()):
        for method, rs in sorted(by_method.items()):
            iou = np.array([np.nan if r["iou"] is None else r["iou"] for r in rs])
            ok = 100 * np.array([r["closed_loop_success"] for r in rs])
            cell = "no grid" if np.isnan(iou).all() else f"{iou.mean():.4f}{sd(iou)}"
            deep = 100 * np.array([next((d["success_rate"] for d in r.get("closed_loop_inside") or []
                                         if d["margin"] == 0.05), np.nan) for r in rs])
            deep_cell = "-" if np.isnan(deep).any() else f"{deep.mean():.2f}%{sd(deep, 2)}"
            print(f"| {system} ({f'grid {points}' if points else 'no grid'}) | {budget} | {method} | {len(rs)} | "
                  f"{cell} | {ok.mean():.2f}%{sd(ok, 2)} | {deep_cell} | {np.mean([r['wall_s'] for r in rs]):.0f} |")
        vanilla, against = by_method.get("vanilla"), budget
        if "madr" in by_method and vanilla is None and points:  # vanilla ignores `mpc:`: a budget alike but for it
            against = vanilla_stand_in(system, budget, [b for (s, b, p), ms in groups.items()
                                                         if (s, p) == (system, points) and "vanilla" in ms])
            vanilla = groups[(system, against, points)]["vanilla"] if against else None
        if "madr" in by_method and vanilla and points:
            of = "" if against == budget else f" (vanilla: the `{against}` runs; the presets differ only in `mpc:`)"
            compared = (("iou", "IOU", 1, 4), ("closed_loop_success", "closed loop", 100, 2))
            gaps = (_difference([k * r[key] for r in by_method["madr"]], [k * r[key] for r in vanilla], name, digits)
                    for key, name, k, digits in compared)
            diffs.append(f"{system} {budget}: MADR - vanilla {', '.join(gaps)} ({len(by_method['madr'])} and "
                         f"{len(vanilla)} seeds){of}")
    print("\n".join([""] + diffs) if diffs else "")
    summary = nogrid_summary(records)
    if summary:
        print("\n" + "\n".join(summary))
    against_truth = truth_summary(records)
    if against_truth:
        print("\nCertificates against the grid (`--samples` uniform box samples, V(x, T) >= delta against "
              "V_grid(x, T) > 0):\n" + "\n".join(against_truth))
    nogrid = [r for r in records if r.get("certified") is not None]
    if nogrid:
        print("\n| system | budget | method | seed | value's set share | certified share (eps, beta) | delta | k / n | "
              "success vs value d* | success vs MPC |")
        print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in sorted(nogrid, key=lambda r: (r["system"], r["budget"], r["method"], r["seed"])):
            mpc = r.get("closed_loop_success_mpc")
            levels = f"({r['epsilon']:g}, {r['beta']:g})"
            if "certificate_refused" in r:  # refused: the calibrated level set is too small to sample
                why = r["certificate_refused"].removeprefix("madr: error: ").split("; ")[0]
                cells = [f"{100 * r['value_set_share']:.2f}%", f"empty {levels}: {why}", "-", "-"]
            elif not r["certified"]:  # every attempt's test failed: nothing is certified
                cells = [f"{100 * r['uncorrected_share']:.2f}%", f"not certified {levels}: epsilon_hat "
                         f"{r['epsilon_hat']:.3g} at the last level", f"{r['delta']:.4g}", f"{r['k']} / {r['n']}"]
            else:
                cells = [f"{100 * r['uncorrected_share']:.2f}%", f"{100 * r['certified_share']:.2f}% {levels}",
                         f"{r['delta']:.4g}", f"{r['k']} / {r['n']}"]
            print(f"| {r['system']} | {r['budget']} | {r['method']} | {r['seed']} | " + " | ".join(cells) + " | "
                  f"{100 * r['closed_loop_success']:.2f}% | "
                  + ("-" if mpc is None else f"{100 * mpc:.2f}% (n {r['closed_loop_mpc_n']})") + " |")


def truth_summary(records: list) -> list[str]:
    """Lines of the certificates scored against a grid (records with ``certificate_truth``): per (system, budget,
    method) the mean +- sd over seeds of the certified share, the truly reach-avoid-able share, the recovery (the
    certified part of the truth), the certified false-safe share (certified, the grid says lost: mean and worst
    seed) and the uncorrected set's false-safe share, all over the same uniform box samples. A run whose test
    failed (``certified`` false) certified nothing: its certified share, recovery and false-safe count 0."""
    groups: dict = {}
    for r in records:
        if r.get("certificate_truth"):
            groups.setdefault((r["system"], r["grid_points"], r["budget"], r["method"]), []).append(r)
    if not groups:
        return []
    out = ["| system (grid) | budget | method | seeds | (eps, beta) | certified, % of box | truly reach-avoid-able | "
           "recovery | certified false-safe, % of box (worst seed) | uncorrected false-safe |",
           "|---|---|---|---:|---|---:|---:|---:|---:|---:|"]
    cell = lambda a, d=2: f"{np.mean(a):.{d}f}" + (f" +- {np.std(a, ddof=1):.{d}f}" if len(a) > 1 else "")
    for (system, points, budget, method), rs in sorted(groups.items()):
        nothing = dict.fromkeys(("certified_share", "certified_recovery", "certified_false_safe"), 0.0)
        t = [r["certificate_truth"] if r.get("certified", True) else {**r["certificate_truth"], **nothing} for r in rs]
        fs = [100 * x["certified_false_safe"] for x in t]
        levels = sorted({(r["epsilon"], r["beta"]) for r in rs})
        out.append(f"| {system} ({points}) | {budget} | {method} | {len(rs)} | "
                   + ", ".join(f"({e:g}, {b:g})" for e, b in levels) + " | "
                   f"{cell([100 * x['certified_share'] for x in t])}% | {cell([100 * x['true_safe_share'] for x in t])}% | "
                   f"{cell([100 * x['certified_recovery'] for x in t], 1)}% | {cell(fs, 3)} ({max(fs):.3f}) | "
                   f"{cell([100 * x['uncorrected_false_safe'] for x in t], 3)} |")
    return out


def won_share(r: dict, against: str = "mpc") -> float | None:
    """Share of the sampling box that the value calls winnable *and* from which its closed loop wins against
    ``against`` (``mpc``: the online adversarial MPC; ``value``: the value's own d*): ``value_set_share`` times
    the success rate from uniform starts in the value's set. Both factors are estimated from independent
    uniform draws, so the product estimates that share without bias (up to rejection sampling's stopping)."""
    rate = r.get("closed_loop_success_mpc" if against == "mpc" else "closed_loop_success")
    return None if rate is None or r.get("value_set_share") is None else r["value_set_share"] * rate


def nogrid_summary(records: list) -> list[str]:
    """Lines of the no-grid games' seed summary: per (system, budget, method) the mean +- sd over seeds of the
    value's set share, the closed-loop success against the value's d* and against the MPC adversary, and the
    share of the box won against the MPC (``won_share``); then MADR - vanilla on those with standard errors."""
    groups: dict = {}
    for r in records:
        if not r["grid_points"] and r.get("closed_loop_success_mpc") is not None:
            groups.setdefault((r["system"], r["budget"]), {}).setdefault(r["method"], []).append(r)
    if not groups:
        return []
    cols = (("value_set_share", "value's set, % of box", lambda r: r["value_set_share"]),
            ("closed_loop_success", "success vs value d*", lambda r: r["closed_loop_success"]),
            ("closed_loop_success_mpc", "success vs MPC", lambda r: r["closed_loop_success_mpc"]),
            ("won_share", "won vs MPC, % of box", won_share))
    out = ["| system | budget | method | seeds | " + " | ".join(c[1] for c in cols) + " |",
           "|---|---|---|---:|" + "---:|" * len(cols)]
    gaps = []
    for (system, budget), by_method in sorted(groups.items()):
        for method, rs in sorted(by_method.items()):
            cells = []
            for _, _, get in cols:
                a = 100 * np.array([get(r) for r in rs])
                cells.append(f"{a.mean():.2f}%" + (f" +- {a.std(ddof=1):.2f}" if a.size > 1 else " (1 seed)"))
            out.append(f"| {system} | {budget} | {method} | {len(rs)} | " + " | ".join(cells) + " |")
        if "madr" in by_method:
            against = budget if "vanilla" in by_method else vanilla_stand_in(
                system, budget, [b for (s, b), ms in groups.items() if s == system and "vanilla" in ms])
            if against:
                madr, vanilla = by_method["madr"], groups[(system, against)]["vanilla"]
                of = "" if against == budget else f" (vanilla: the `{against}` runs; the presets differ only in `mpc:`)"
                parts = (_difference([100 * get(r) for r in madr], [100 * get(r) for r in vanilla], name, 2)
                         for _, name, get in cols)
                gaps.append(f"{system} {budget}: MADR - vanilla (points) {', '.join(parts)} ({len(madr)} and "
                            f"{len(vanilla)} seeds){of}")
    return out + ([""] + gaps if gaps else [])


BUDGET_ORDER = ("quick", "medium", "focus", "hold", "warm", "warm_refresh",  # the presets in the order they came
                "warm_refresh+search100x10_steps16k", "warm_refresh+search100x10_steps24k")
# A budget stored under its screen's name that later became a preset: the plot names the preset. The `warm_search`
# and `warm_long` presets read their value through `model.project: read`; these records are the runs' raw readings
# (the read IOU is in `reach_avoid_projection.json`: `warm_search` +0.0009 in 3D and +0.0033 in 4D, `warm_long`
# +0.0008 in 3D, on average over 3 seeds).
PRESET_OF = {"warm_refresh+search100x10_steps16k": "warm_search\n(raw)",
             "warm_refresh+search100x10_steps24k": "warm_long\n(raw)"}
MARKS = {"iou": 0.98, "closed_loop_success": 0.99}  # issue 29's marks at medium
COLOURS = {"vanilla": "tab:orange", "mpc": "tab:green", "madr": "tab:blue"}  # the methods, in plotting order


def plot(args=None) -> Path:
    """IOU and closed-loop success of every grid game's records by budget (a dot a seed, a dash the mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = [r for r in (json.loads(RESULTS.read_text()) if RESULTS.exists() else [])
               if r["iou"] is not None and r["budget"] in BUDGET_ORDER]
    games = sorted({(r["system"], r["grid_points"]) for r in records})
    if not games:
        sys.exit(f"{RESULTS} holds no grid-game records of the budgets {', '.join(BUDGET_ORDER)}")
    fig, axes = plt.subplots(len(games), 2, figsize=(14, 3.6 * len(games)), squeeze=False)
    for row, (system, points) in zip(axes, games):
        mine = [r for r in records if (r["system"], r["grid_points"]) == (system, points)]
        budgets = [b for b in BUDGET_ORDER if any(r["budget"] == b for r in mine)]
        has = lambda b, method: any(r["budget"] == b and r["method"] == method for r in mine)
        with_vanilla = [b for b in budgets if has(b, "vanilla")]
        ticks = [PRESET_OF.get(b, b) if b in with_vanilla
                 else f"{PRESET_OF.get(b, b)}\n(vanilla:\n{vanilla_stand_in(system, b, with_vanilla) or 'none'})"
                 for b in budgets]
        for ax, key, label in zip(row, ("iou", "closed_loop_success"), ("IOU with the grid", "closed-loop success")):
            methods = [m for m in COLOURS if any(r["method"] == m for r in mine)]
            for j, method in enumerate(methods):
                shown = [b for b in budgets if has(b, method)]
                for i, b in enumerate(budgets):
                    ys = [r[key] for r in mine if r["budget"] == b and r["method"] == method]
                    if not ys:
                        continue
                    x = i + (j - (len(methods) - 1) / 2) * 0.72 / len(methods)
                    ax.hlines(np.mean(ys), x - 0.3 / len(methods), x + 0.3 / len(methods), color=COLOURS[method], lw=2,
                              label=method if b == shown[0] else None)
                    ax.plot([x] * len(ys), ys, "o", ms=4, color=COLOURS[method], alpha=0.7)
            ax.axhline(MARKS[key], ls="--", lw=1, color="k")
            vals = [r[key] for r in mine]
            ax.set_ylim(min(vals) - 0.02, max(max(vals), MARKS[key]) + 0.01)
            ax.set_xticks(range(len(budgets)), ticks, fontsize=7.5)
            ax.set_ylabel(label)
            ax.set_title(f"{system} (grid {points}): {label}", fontsize=10)
        row[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Reach-avoid: each dot a seed, each dash the mean of the seeds; dashed: issue 29's marks\n"
                 "(vanilla reads no MPC labels: a budget that differs only in `mpc:` shares its runs)", fontsize=10)
    fig.tight_layout()
    out = RESULTS.with_suffix(".png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(out)
    return out


def convergence_rows(system: str) -> list[dict]:
    """The rows of ``CONVERGENCE`` for ``system`` (none if the file does not exist)."""
    return [r for r in (json.loads(CONVERGENCE.read_text()) if CONVERGENCE.exists() else []) if r["system"] == system]


def grid_points(name: str) -> int:
    """Points per dimension of a grid named as in ``CONVERGENCE`` (``grid61`` -> 61)."""
    return int(name.removeprefix("grid"))


def converge_plot(args) -> Path:
    """The grid's set share against its points per dimension, and each stored run's IOU against each grid it was
    scored with (a dot a seed, a line through the means of a method and budget), from ``CONVERGENCE``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = convergence_rows(args.system)
    share = {}
    for r in rows:
        if r["compared"].startswith("grid"):
            share[grid_points(r["compared"])] = r["set_share"]
            share[grid_points(r["reference"])] = r["reference_set_share"]
    if not share:
        sys.exit(f"{CONVERGENCE} holds no grid-against-grid rows of {args.system}: run `reach_avoid.py converge "
                 f"--system {args.system} --points N1 N2 ...` first")
    fig, (left, right) = plt.subplots(1, 2, figsize=(14, 4.2))
    ns = sorted(share)
    left.plot(ns, [100 * share[n] for n in ns], "ko-", label="grid")
    groups: dict = {}
    for r in rows:
        if not r["compared"].startswith("grid"):
            groups.setdefault((r["method"], r["budget"]), {}).setdefault(grid_points(r["reference"]), []).append(r)
    budgets = sorted({b for _, b in groups})
    styles = {b: ("-", "--", "-.", ":")[i % 4] for i, b in enumerate(budgets)}
    finest = max(share)
    for k, ((method, budget), by_grid) in enumerate(sorted(groups.items())):
        name = f"{method}, {PRESET_OF.get(budget, budget).replace(chr(10), ' ')}"
        colour, style = COLOURS.get(method, f"C{k}"), styles[budget]
        xs = sorted(by_grid)
        for n in xs:
            right.plot([n] * len(by_grid[n]), [r["iou"] for r in by_grid[n]], "o", ms=3, color=colour, alpha=0.6)
        right.plot(xs, [np.mean([r["iou"] for r in by_grid[n]]) for n in xs], style, color=colour, marker="_",
                   ms=12, label=name)
        if finest in by_grid:  # the runs scored against the finest grid: their sets beside the grid's
            left.axhline(100 * np.mean([r["set_share"] for r in by_grid[finest]]), ls=style, lw=1, color=colour,
                         label=f"{name} (mean set)")
    grid_iou = {grid_points(r["compared"]): r["iou"] for r in rows
                if r["compared"].startswith("grid") and grid_points(r["reference"]) == finest}
    if grid_iou:
        right.plot(sorted(grid_iou), [grid_iou[n] for n in sorted(grid_iou)], "ks:", label=f"grid N vs grid {finest}")
    right.axhline(MARKS["iou"], ls="--", lw=1, color="k")
    left.set_xlabel("grid points per dimension")
    left.set_ylabel("reach-avoid set at tau = T, % of the box")
    left.set_title(f"{args.system}: the grid's set grows with its resolution", fontsize=10)
    right.set_xlabel("reference grid, points per dimension")
    right.set_ylabel("IOU with the reference grid")
    right.set_title("each run against each grid it was scored with (dashed: issue 29's 0.98)", fontsize=10)
    for ax in (left, right):
        ax.set_xticks(ns)
    left.legend(fontsize=7, loc="best")
    right.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: the runs fill the axes
    fig.tight_layout()
    out = CONVERGENCE.with_name(f"{CONVERGENCE.stem}_{args.system}.png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(out)
    return out


def converge_table(args) -> list[str]:
    """Each method and budget's IOU against each reference grid (mean +- sd over seeds) and every other method's
    paired difference from MADR at the same budget and reference (over the seeds both have: the mean of the
    per-seed differences, SE = their sd / sqrt(n)), from ``CONVERGENCE``; printed and returned as lines."""
    rows = convergence_rows(args.system)
    if not rows:
        sys.exit(f"{CONVERGENCE} holds no rows of {args.system}: run `reach_avoid.py converge --system "
                 f"{args.system} --points N1 N2 ...` first")
    pct = lambda rs, key: f"{100 * np.mean([r.get(key, np.nan) for r in rs]):.2f}"
    lines = ["| compared | reference | seeds | IOU | false safe % | false unsafe % | set % | reference set % |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in sorted((r for r in rows if r["compared"].startswith("grid")),
                    key=lambda r: (grid_points(r["reference"]), grid_points(r["compared"]))):
        lines.append(f"| {r['compared']} | {r['reference']} | - | {r['iou']:.4f} | {pct([r], 'false_safe')} | "
                     f"{pct([r], 'false_unsafe')} | {pct([r], 'set_share')} | {pct([r], 'reference_set_share')} |")
    groups: dict = {}
    for r in rows:
        if not r["compared"].startswith("grid"):
            groups.setdefault((r["budget"], grid_points(r["reference"]), r["method"]), {})[r["run_seed"]] = r
    for (budget, ref, method), by_seed in sorted(groups.items()):
        rs = [by_seed[s] for s in sorted(by_seed)]
        iou = np.array([r["iou"] for r in rs])
        spread = f" +- {iou.std(ddof=1):.4f}" if iou.size > 1 else ""
        lines.append(f"| {method}, {budget} | grid{ref} | {iou.size} | {iou.mean():.4f}{spread} | "
                     f"{pct(rs, 'false_safe')} | {pct(rs, 'false_unsafe')} | {pct(rs, 'set_share')} | "
                     f"{pct(rs, 'reference_set_share')} |")
    for (budget, ref, method), by_seed in sorted(groups.items()):
        madr = groups.get((budget, ref, "madr"), {})
        seeds = sorted(set(by_seed) & set(madr))
        if method == "madr" or len(seeds) < 2:
            continue
        d = np.array([by_seed[s]["iou"] - madr[s]["iou"] for s in seeds])
        lines.append(f"{args.system} {budget} against grid{ref}: {method} - madr IOU = {d.mean():+.4f} "
                     f"(SE {d.std(ddof=1) / np.sqrt(d.size):.4f}, paired over seeds {', '.join(map(str, seeds))})")
    print("\n".join(lines))
    return lines


def _system_argument(p) -> None:
    p.add_argument("--system", required=True, help=GRID_SYSTEMS)


def _grid_arguments(p) -> None:
    _system_argument(p)
    p.add_argument("--points", type=int, default=101, help="grid points per state dimension")


def _converge_arguments(p) -> None:
    _system_argument(p)
    p.add_argument("--points", type=int, nargs="+", default=[101, 151], help="grid sizes; the largest is the reference")
    p.add_argument("--samples", type=int, default=200_000, help="uniform box samples (those of evaluate brt, seed 0)")


def _run_arguments(p) -> None:
    p.add_argument("--system", required=True, help=RUN_SYSTEMS)
    p.add_argument("--grid-points", type=int, default=101, help="0: no grid (iou null)")
    p.add_argument("--methods", default="vanilla,madr", help="comma list of vanilla, mpc, madr")
    p.add_argument("--budgets", default="quick", help="comma list of presets")
    p.add_argument("--steps", type=int, default=0, help="train this many steps instead of the preset's (the "
                   "curriculum keeps its shape); the budget is recorded as PRESET-<steps>steps")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (one run each)")
    p.add_argument("--samples", type=int, default=200_000, help="uniform box samples for the IOU")
    p.add_argument("--n", type=int, default=5000, help="closed-loop rollouts")
    p.add_argument("--dt", type=float, default=0.01, help="closed-loop time step [s]")
    p.add_argument("--mpc-n", type=int, default=0, help="also this many rollouts against the online MPC adversary")
    p.add_argument("--mpc-dt", type=float, default=0.02, help="time step of the MPC-adversary rollouts [s]")
    p.add_argument("--verify", action="store_true", help="also madr verify at epsilon 1e-3, beta 1e-10")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a config override passed to madr train (repeatable); needs --variant")
    p.add_argument("--variant", default="", help="the overrides' name: the budget is recorded as PRESET+VARIANT")
    p.add_argument("--verify-n", type=int, default=100_000, help="the certificate's calibration samples (a small "
                   "set needs fewer: madr verify names the largest n it can draw)")


def main() -> None:
    subcommands(__doc__.splitlines()[0], {"grid": (grid, _grid_arguments), "run": (run, _run_arguments),
                                          "refine": (refine, _refine_arguments),
                                          "certificate-spread": (certificate_spread, _spread_arguments),
                                          "certificate-spread-table": (certificate_spread_table, None),
                                          "converge": (converge, _converge_arguments),
                                          "converge-plot": (converge_plot, _system_argument),
                                          "converge-table": (converge_table, _system_argument),
                                          "projection": (projection, _projection_arguments), "table": (table, None),
                                          "plot": (plot, None)})


if __name__ == "__main__":
    main()
