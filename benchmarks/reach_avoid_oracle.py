"""The ceiling for labels on a reach-avoid grid game: the preset's network trained with *exact* grid values.

    .venv/bin/python benchmarks/reach_avoid_oracle.py run --system double_integrator_goal4d --grid-points 41 \\
        --budget hold --seeds 0 1 2 --modes pde+oracle oracle
    .venv/bin/python benchmarks/reach_avoid_oracle.py table
    .venv/bin/python benchmarks/reach_avoid_oracle.py labels runs/reach_avoid/double_integrator_goal4d-madr-hold-s0 \\
        --grid-points 41 --mpc 10x0.05:50:5 10x0.05:100:10 30x0.1:50:5 30x0.1:100:10
    .venv/bin/python benchmarks/reach_avoid_oracle.py label-pairs \\
        runs/reach_avoid/double_integrator_goal4d-madr-warm_refresh+search100x10_steps24k-s0 --grid-points 41
    .venv/bin/python benchmarks/reach_avoid_oracle.py errors runs/reach_avoid/double_integrator_goal4d-madr-hold-s0 \\
        --grid-points 41
    .venv/bin/python benchmarks/reach_avoid_oracle.py errors runs/reach_avoid/double_integrator_goal4d-madr-hold-s0 \\
        --grid runs/reach_avoid/double_integrator_goal4d_grid41_v3.npz
    .venv/bin/python benchmarks/reach_avoid_oracle.py grid-loop --system double_integrator_goal4d --grid-points 41 \\
        --seeds 0 1 2 --dt 0.01 0.005
    .venv/bin/madr grid double_integrator_goal4d --objective reach_avoid --grid 41,41,81,81 --bounds vx=-3:3 \\
        --bounds vy=-3:3 --out runs/reach_avoid/double_integrator_goal4d_grid41_v3.npz
    .venv/bin/python benchmarks/reach_avoid_oracle.py grid-compare --system double_integrator_goal4d \\
        --grid-points 41 --reference runs/reach_avoid/double_integrator_goal4d_grid41_v3.npz

Issue 29 asks for a reach-avoid set IOU >= 0.98 against the grid. MADR's labels come from short MPC rollouts
that bootstrap on the network's own value; no label can be better than the exact one, so this measures what
exact labels would give: it trains the
preset's network (method ``vanilla``'s config: same architecture, steps, curriculum, collocation) with the
PDE loss plus mean |V - V_grid| on 2,048 uniform states per step at one stored grid time (``pde+oracle``:
the MPC loss's shape with perfect labels, weight 1), or with the labels alone (``oracle``: regression, no
PDE). ``pde`` is the vanilla step itself (``benchmarks/oracle_labels.py``'s ``train_one``). If ``pde+oracle``
is far above the stored vanilla and MADR records of the same preset, better labels can pay at this budget;
if not, the network and its steps are the limit; ``oracle`` says what the network can represent at all.

Scored as ``madr evaluate brt`` scores the stored runs: IOU of ``{V(x, T) > 0}`` with the grid's set on
``--samples`` uniform box samples (seed 0), and the same at every other stored grid time; ``iou_read``, the
same with the value read through ``model.project: read``; and, as ``reach_avoid.py run`` scores a stored run, the
closed loop (``--n`` rollouts of the value's ``u*`` against its own ``d*`` at ``--dt``, from states both the value
and the grid call reach-avoid-able, seeded by the training seed: ``closed_loop_success`` and how the failures
failed). Records go to
``benchmarks/results/reach_avoid_oracle.json`` keyed by ``system, objective, mode, budget, seed,
grid_points``; the labels are the grid's own values, so the IOU at label times is not an independent test
of generalisation: only of fit.

``labels`` asks how far from the grid the labels are that MADR's MPC makes: from a trained run's network (its
``u*`` / ``d*`` as the opponent, at the final tau = T), one dataset of ``--starts`` uniform starts per
perspective for each MPC setting ``HxDT:N:K`` (horizon steps x step, samples, iterations; the run's other MPC
fields), trajectory labels included, each compared with the grid value linearly interpolated between the
grid's stored times. Printed and stored (``benchmarks/results/reach_avoid_labels.json``): mean label - V_grid
(negative: pessimistic for player I) and mean |label - V_grid| near the set's edge (|V_grid| < 0.2), and the
network's own V - V_grid at the same label states.

``label-pairs`` asks whether the two perspectives' labels bracket the game's value: both perspectives label the
same ``--starts`` uniform states at tau = T (one start label each, no trajectory labels; the search ``--mpc``,
warm-started from the network's closed loop by default). Against a perfect search, the control label (player I's
best response to the network's ``d*``) is at or above the value and the disturbance label (player II's best
response to its ``u*``) at or below it. Printed and stored (``benchmarks/results/reach_avoid_label_pairs.json``),
for all states and bands near the set's edge (``--near``): each of the network, the control label, the
disturbance label, their midpoint and the network clipped into their bracket against the grid (mean error, mean
|error|, the share whose sign agrees, i.e. set membership), and the share of states whose grid value lies inside
the bracket, above it and below it.

``grid-loop`` asks whether the closed-loop mark (99% of the starts reach the target safely) is within reach of
the truth itself: the grid value's own ``u*`` against its own ``d*`` (``grid_players``: the gradient of ``V_grid``
at the time-to-go left), from ``--n`` uniform states with ``V_grid(x, T) > 0`` per seed, at each ``--dt``; scored
as ``madr evaluate safety`` scores a learned value (success, the failure split, the rate from deeper inside).
Stored in ``benchmarks/results/reach_avoid_grid_loop.json`` keyed by ``system, objective, grid_points, seed, n,
dt``. A learned loop starts where both the value and the grid say reach-avoid-able, this one where the grid does.
Each record also says which share of the rollouts left the grid's domain outside the failure set (the rollout's
``left_domain``, ``madr.rollout.rollout_outcome``, for the grid's axes; there the grid clamps its states, so its
gradient is not the value's) and the success of the rest; ``run`` records
the same for its network's closed loop and the box it was trained on (``closed_loop_left_domain``,
``closed_loop_success_in_domain``).

``grid-compare`` asks whether the grid a benchmark scores against is the game's truth on the sampling box: the
``--grid-points`` grid (on the box) against a ``--reference`` grid of the same game, typically one whose domain
is wider on a dimension the box bounds and the dynamics do not (``madr grid --bounds``): IOU of their sets at
every stored time on ``--samples`` uniform box samples (seed 0), and where they disagree by depth in the box
along the widened dimensions. Stored in ``benchmarks/results/reach_avoid_grid_domain.json``. ``grid-loop
--grid FILE`` plays such a grid's own closed loop (records then carry its ``grid_domain``).

``errors`` says where a trained run's set is wrong (printed only): on ``--samples`` uniform box samples (seed 0)
at tau = T, for each class of state (false unsafe: the grid's set, not the value's; true safe; true unsafe; false
safe) its share of the box, the mean value error, dV/dtau, |HJI residual|, target margin h = -g and failure
margin l; and, at three times-to-go, how often the value breaks the bounds every reach-avoid value obeys,
``min(h, l) = V(x, 0) <= V(x, tau) <= l``. With ``--grid FILE`` of a domain wider than the box (in place of
``--grid-points``), it also gives, at three times-to-go, where the value and that grid disagree by depth in the
box along the widened dimensions (0 on the box's face, 1 at its centre): errors the box's edge causes are
largest at depth 0.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness import REPO, fmt, mean_std, provenance, store, subcommands  # noqa: E402
from benchmarks.harness.records import load_results  # noqa: E402
from benchmarks.reach_avoid import closed_loop_fields, grid_path  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "reach_avoid_oracle.json"
LABELS = REPO / "benchmarks" / "results" / "reach_avoid_labels.json"
LABEL_PAIRS = REPO / "benchmarks" / "results" / "reach_avoid_label_pairs.json"
GRID_LOOP = REPO / "benchmarks" / "results" / "reach_avoid_grid_loop.json"
GRID_DOMAIN = REPO / "benchmarks" / "results" / "reach_avoid_grid_domain.json"
STORED = REPO / "benchmarks" / "results" / "reach_avoid.json"
IDENTITY = ("system", "objective", "mode", "budget", "seed", "grid_points", "label_pool")
MODES = ("pde", "pde+oracle", "oracle")


def run(args) -> None:
    import dataclasses

    import jax
    import jax.numpy as jnp

    from benchmarks.oracle_labels import train_one
    from madr.evaluate.brt import check_grid_matches, set_metrics
    from madr.evaluate.safety import safety_metrics
    from madr.grid import GridSolution, lifted_value
    from madr.systems.registry import make_system
    from madr.training.config import ConfigError, apply_overrides, load_preset, parse_overrides, steps_overrides
    from madr.training.trainer import TrainedValue

    if bool(args.set) != bool(args.variant):
        sys.exit("--set and --variant go together: name the overrides (the budget is recorded as BUDGET+VARIANT)")
    if args.n < 0 or not args.dt > 0:
        sys.exit(f"--n must be >= 0 (closed-loop rollouts; 0: none) and --dt > 0 [s]; got --n {args.n} --dt {args.dt}")
    for mode in args.modes:
        if mode not in MODES:
            sys.exit(f"--modes: each must be one of {', '.join(MODES)}; got {mode!r}")
    try:  # the overrides and the preset checked before the grid is read
        overrides = parse_overrides(args.set or [])
        base = load_preset(args.system, args.budget)
        apply_overrides(base, overrides)
    except ConfigError as e:
        sys.exit(str(e))
    grid = GridSolution.load(grid_path(args.system, args.grid_points))
    budget = args.budget if not args.steps else f"{args.budget}-{args.steps}steps"
    budget += f"+{args.variant}" if args.variant else ""
    for seed in args.seeds:
        for mode in args.modes:
            over = {"method": "vanilla", "train.seed": seed}
            if args.steps:
                over = steps_overrides(base, "vanilla", args.steps, over)
            cfg = apply_overrides(base, {**over, **overrides})
            system = make_system(cfg.system, **cfg.system_params)
            check_grid_matches(system, grid, cfg.objective)
            t0 = time.perf_counter()
            tick = lambda k: print(f"  {mode} seed {seed}: step {k}/{cfg.train.steps}, "
                                   f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            system, model, params, wall, loss = train_one(cfg, grid, mode, args.label_batch, system, tick,
                                                          args.label_pool)
            xs = jnp.asarray(system.sample_states(jax.random.PRNGKey(0), args.samples))
            by_tau = {}
            for i, tau in enumerate(np.asarray(grid.taus)):
                if i == 0:
                    continue
                vl = model.batch_value(params, xs, jnp.full(xs.shape[0], float(tau), jnp.float32))
                by_tau[f"{tau:.2f}"] = round(float(set_metrics(vl, lifted_value(grid, xs, i, system))["iou"]), 5)
            vl = model.batch_value(params, xs, jnp.full(xs.shape[0], float(grid.taus[-1]), jnp.float32))
            truth = lifted_value(grid, xs, -1, system)
            m = set_metrics(vl, truth)
            trained = TrainedValue(cfg, system, model, params, cfg.train.steps, {})
            read = dataclasses.replace(trained, model=dataclasses.replace(model, project="read"))
            # As reach_avoid.py scores a stored run (`madr evaluate safety RUN --grid G --n N --dt DT --seed S`).
            loop = {}
            if args.n:
                c = safety_metrics(trained, n=args.n, seed=seed, dt=args.dt, grid=grid)
                loop = closed_loop_fields(c)  # with which rollouts left the box it was trained on
            rec = {"system": args.system, "objective": cfg.objective, "mode": mode, "budget": budget,
                   "seed": seed, "grid_points": args.grid_points, "iou": m["iou"], "false_safe": m["false_safe"],
                   "false_unsafe": m["false_unsafe"], "learned_set_share": 1.0 - m["learned_unsafe_volume"],
                   "grid_set_share": 1.0 - m["grid_unsafe_volume"], "iou_by_tau": by_tau, "samples": args.samples,
                   "iou_read": set_metrics(read.value(xs, jnp.full(xs.shape[0], float(grid.taus[-1]), jnp.float32)),
                                           truth)["iou"],
                   **loop,
                   "label_batch": args.label_batch, "label_pool": args.label_pool, "steps": cfg.train.steps,
                   "final_loss": loss, **({"overrides": list(args.set)} if args.set else {}),
                   "wall_s": round(wall, 1), "command": " ".join(["benchmarks/reach_avoid_oracle.py", *sys.argv[1:]]),
                   **provenance()}
            store(RESULTS, rec, IDENTITY)
            shown = ("system", "mode", "label_pool", "budget", "seed", "iou", "iou_read", "closed_loop_success",
                     "learned_set_share", "wall_s")
            print({k: rec.get(k) for k in shown}, flush=True)


def table(_args=None) -> None:
    """Oracle modes beside the stored vanilla and MADR records of the same system, budget and grid."""
    rows = load_results(RESULTS)
    stored = load_results(STORED)
    keys = sorted({(r["system"], r["budget"], r["grid_points"]) for r in rows})
    print("| system | budget | grid | training | IOU mean ± sd | seeds | learned set, % of box |")
    print("|---|---|---:|---|---:|---:|---:|")
    for system, budget, points in keys:
        same = lambda r: r["system"] == system and r["budget"] == budget and r["grid_points"] == points
        pools = sorted({r.get("label_pool") or 0 for r in rows if same(r)})
        groups = [(f"`{mode}` (grid labels{f', a fixed pool of {pool:,}' if pool else ''})",
                   [r for r in rows if same(r) and r["mode"] == mode and (r.get("label_pool") or 0) == pool])
                  for mode in MODES for pool in pools]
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


def grid_in_time(grid, system, xs, taus):
    """The grid's value at states ``xs`` (B, n) and times-to-go ``taus`` (B,): linear between stored times."""
    from madr.grid import lifted_value

    stored = np.asarray(grid.taus, float)
    i = np.clip(np.searchsorted(stored, taus, side="right") - 1, 0, len(stored) - 2)
    w = np.clip((taus - stored[i]) / (stored[i + 1] - stored[i]), 0.0, 1.0)
    out = np.empty(len(xs))
    for k in np.unique(i):
        sel = i == k
        a, b = (np.asarray(lifted_value(grid, xs[sel], j, system)) for j in (k, k + 1))
        out[sel] = (1 - w[sel]) * a + w[sel] * b
    return out


def run_and_grid(args):
    """The trained run ``args.run`` and its game's grid: ``args.grid`` (a file) or the harness's grid of
    ``args.grid_points`` points (refused in one line if they describe different games)."""
    from madr import load_value

    tv = load_value(args.run)
    return tv, grid_of(tv.system, getattr(args, "grid", None), args.grid_points, tv.config.objective)[0]


def mpc_setting(setting: str) -> tuple[int, float, int, int]:
    """``HxDT:N:K`` (horizon steps x step seconds, samples, iterations) -> ``(H, DT, N, K)``."""
    try:
        hd, n_s, n_k = setting.split(":")
        h, dt = hd.split("x")
        return int(h), float(dt), int(n_s), int(n_k)
    except ValueError:
        sys.exit(f"--mpc: each must be HxDT:N:K, e.g. 10x0.05:50:5; got {setting!r}")


def label_mpc(tv, perspective: str, setting: tuple[int, float, int, int], warm_start: str, opponent_time,
              trajectory_labels: bool | None = None):
    """The run's MPC (its config's fields) from ``perspective`` with the searched ``setting`` ``(H, DT, N, K)``,
    ``warm_start``, ``opponent_time`` (None: the run's) and ``trajectory_labels`` (None: the run's)."""
    from madr.mpc import MPC

    H, DT, N, K = setting
    m = tv.config.mpc
    return MPC(tv.system, tv.model.value, perspective=perspective, objective=tv.config.objective, samples=N,
               iterations=K, horizon_steps=H, dt=DT, integrator=m.integrator, mode=m.mode,
               temperature=m.temperature, std_decay=m.std_decay, opponent_time=opponent_time or m.opponent_time,
               trajectory_labels=m.trajectory_labels if trajectory_labels is None else trajectory_labels,
               warm_start=warm_start)


def labels(args) -> None:
    import jax

    from madr.mpc import generate_dataset

    tv, grid = run_and_grid(args)
    system, m = tv.system, tv.config.mpc
    T = float(system.horizon)
    print(f"# {args.run}: MPC labels at tau_c = T = {T:g} s, {args.starts} uniform starts per perspective, against "
          f"the {args.grid_points}-point grid; near: |V_grid| < {args.near}")
    print(f"# search start: {args.warm_start}; opponent's gradient at: {args.opponent_time or m.opponent_time}")
    print("| MPC (H x dt, N, K) | perspective | near labels | label - V_grid | abs | network - V_grid | abs | s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for setting in args.mpc:
        H, DT, N, K = mpc_setting(setting)
        for perspective in ("control", "disturbance"):
            mpc = label_mpc(tv, perspective, (H, DT, N, K), args.warm_start, args.opponent_time)
            t0 = time.perf_counter()
            d = generate_dataset(mpc, tv.params, jax.random.PRNGKey(args.seed), args.starts, T, T, m.chunk)
            wall = time.perf_counter() - t0
            vg = grid_in_time(grid, system, d["xs"], d["taus"])
            vn = np.asarray(tv.value(d["xs"], d["taus"]))
            near = np.abs(vg) < args.near
            err, net = d["values"][near] - vg[near], vn[near] - vg[near]
            rec = {"system": system.name, "run": str(args.run), "grid_points": args.grid_points, "horizon_steps": H,
                   "dt": DT, "samples": N, "iterations": K, "perspective": perspective, "starts": args.starts,
                   "warm_start": mpc.warm_start, "opponent_time": mpc.opponent_time,
                   "seed": args.seed, "near": args.near, "near_labels": int(near.sum()),
                   "label_bias": float(err.mean()), "label_abs": float(np.abs(err).mean()),
                   "network_bias": float(net.mean()), "network_abs": float(np.abs(net).mean()),
                   "wall_s": round(wall, 1), **provenance()}
            store(LABELS, rec, ("system", "run", "grid_points", "horizon_steps", "dt", "samples", "iterations",
                                "perspective", "starts", "seed", "near", "warm_start", "opponent_time"))
            print(f"| {H} x {DT:g} s, {N}, {K} | {perspective} | {rec['near_labels']} | {rec['label_bias']:+.4f} | "
                  f"{rec['label_abs']:.4f} | {rec['network_bias']:+.4f} | {rec['network_abs']:.4f} | {wall:.0f} |",
                  flush=True)


def bracket_statistics(v_true, estimates: dict, lower, upper, bands) -> list[dict]:
    """How far each estimate of a value is from ``v_true`` (all arrays (B,)), in each band ``(name, max |v_true|)``
    (None: every state): per estimate ``bias`` (mean estimate - truth), ``abs`` (mean |estimate - truth|) and
    ``sign_agree`` (the share where ``estimate > 0`` iff ``v_true > 0``: the set's membership); and the shares
    where the truth is inside ``[lower, upper]``, above ``upper``, below ``lower``, and where ``lower <= upper``."""
    v_true, lower, upper = (np.asarray(a, float) for a in (v_true, lower, upper))
    out = []
    for name, width in bands:
        sel = np.ones(v_true.shape, bool) if width is None else np.abs(v_true) < width
        t = v_true[sel]
        row = {"band": name, "max_abs_v_true": width, "n": int(sel.sum()), "estimates": {},
               "inside": float(np.mean((lower[sel] <= t) & (t <= upper[sel]))),
               "above_upper": float(np.mean(t > upper[sel])), "below_lower": float(np.mean(t < lower[sel])),
               "ordered": float(np.mean(lower[sel] <= upper[sel]))}
        for key, v in estimates.items():
            est = np.asarray(v, float)[sel]
            e = est - t
            row["estimates"][key] = {"bias": float(e.mean()), "abs": float(np.abs(e).mean()),
                                     "sign_agree": float(np.mean((est > 0) == (t > 0)))}
        out.append(row)
    return out


def label_pairs(args) -> None:
    import jax
    import jax.numpy as jnp

    from madr.mpc import generate_dataset

    tv, grid = run_and_grid(args)
    system, m = tv.system, tv.config.mpc
    T = float(system.horizon)
    setting = mpc_setting(args.mpc)
    x0 = system.sample_states(jax.random.PRNGKey(args.seed), args.starts)
    tau0 = jnp.full((args.starts,), T, x0.dtype)
    vg = grid_in_time(grid, system, np.asarray(x0), np.full(args.starts, T))
    vn = np.asarray(tv.value(x0, tau0))
    start_labels, walls = {}, {}
    for perspective in ("control", "disturbance"):
        mpc = label_mpc(tv, perspective, setting, args.warm_start, args.opponent_time, trajectory_labels=False)
        t0 = time.perf_counter()
        d = generate_dataset(mpc, tv.params, jax.random.PRNGKey(args.seed + 1), args.starts, T, T, m.chunk,
                             starts=(x0, tau0))
        walls[perspective] = round(time.perf_counter() - t0, 1)
        if not np.array_equal(d["xs"], np.asarray(x0)):  # a start label each, in order
            sys.exit(f"{perspective}: the MPC did not label every start once ({d['xs'].shape[0]} of {args.starts})")
        start_labels[perspective] = d["values"]
    vc, vd = start_labels["control"], start_labels["disturbance"]
    estimates = {"network": vn, "control": vc, "disturbance": vd, "midpoint": (vc + vd) / 2,
                 "network_in_bracket": np.clip(vn, np.minimum(vc, vd), np.maximum(vc, vd))}
    bands = [("all", None)] + [(f"|V_grid| < {w:g}", w) for w in args.near]
    rows = bracket_statistics(vg, estimates, vd, vc, bands)
    H, DT, N, K = setting
    rec = {"system": system.name, "run": str(args.run), "grid_points": args.grid_points, "horizon_steps": H, "dt": DT,
           "samples": N, "iterations": K, "starts": args.starts, "seed": args.seed, "tau": T,
           "warm_start": args.warm_start, "opponent_time": args.opponent_time or m.opponent_time, "bands": rows,
           "wall_s": walls, **provenance()}
    store(LABEL_PAIRS, rec, ("system", "run", "grid_points", "horizon_steps", "dt", "samples", "iterations",
                             "starts", "seed", "warm_start", "opponent_time"))
    print(f"# {args.run}: start labels of both perspectives from the same {args.starts} uniform states at tau = T = "
          f"{T:g} s ({H} x {DT:g} s, N {N}, K {K}; search start {args.warm_start}; opponent at "
          f"{rec['opponent_time']}), against the {args.grid_points}-point grid; control {walls['control']:.0f} s, "
          f"disturbance {walls['disturbance']:.0f} s")
    print("| band | states | estimate | - V_grid | abs | sign agrees |")
    print("|---|---:|---|---:|---:|---:|")
    for r in rows:
        for key, e in r["estimates"].items():
            print(f"| {r['band']} | {r['n']} | {key} | {e['bias']:+.4f} | {e['abs']:.4f} | {e['sign_agree']:.4f} |")
    print("\n| band | states | disturbance <= V_grid <= control | V_grid > control | V_grid < disturbance | "
          "disturbance <= control |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['band']} | {r['n']} | {fmt_share(r['inside'])} | {fmt_share(r['above_upper'])} | "
              f"{fmt_share(r['below_lower'])} | {fmt_share(r['ordered'])} |")


def errors(args) -> None:
    import jax
    import jax.numpy as jnp

    from madr.grid import lifted_value
    from madr.objectives import get_objective
    from madr.pde import hji_residual

    tv, grid = run_and_grid(args)
    system, objective = tv.system, tv.config.objective
    xs = jnp.asarray(system.sample_states(jax.random.PRNGKey(0), args.samples))
    l, h = (np.asarray(a) for a in jax.vmap(lambda x: get_objective(objective).margins(system, x))(xs))
    T = float(grid.taus[-1])
    v, dvdtau, dvdx = tv.value_and_grads(xs, jnp.full(xs.shape[0], T, jnp.float32))
    res = np.abs(np.asarray(hji_residual(system, objective, xs, v, dvdtau, dvdx)))
    v, dvdtau, vg = np.asarray(v), np.asarray(dvdtau), np.asarray(lifted_value(grid, xs, -1, system))
    which = Path(args.grid).name if args.grid else f"the {args.grid_points}-point grid"
    print(f"# {args.run} at tau = T = {T:g} s against {which}, {args.samples} box samples")
    print("| states | share of box | V - V_grid | dV/dtau | abs residual | h | l |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    G, L = vg > 0, v > 0
    for name, sel in (("false unsafe (grid set, not V's)", G & ~L), ("true safe", G & L), ("true unsafe", ~G & ~L),
                      ("false safe (V's set, not the grid's)", L & ~G)):
        if sel.any():
            print(f"| {name} | {100 * sel.mean():.2f}% | {np.mean(v[sel] - vg[sel]):+.4f} | {dvdtau[sel].mean():.3f} | "
                  f"{res[sel].mean():.4f} | {h[sel].mean():+.3f} | {l[sel].mean():+.3f} |")
    print("\n| tau s | V < min(h, l) | V > l | max V (grid's max) |")
    print("|---:|---:|---:|---:|")
    for i in sorted({len(grid.taus) // 5, len(grid.taus) // 2, len(grid.taus) - 1}):
        tau = float(grid.taus[i])
        vt = np.asarray(tv.value(xs, jnp.full(xs.shape[0], tau, jnp.float32)))
        print(f"| {tau:g} | {100 * np.mean(vt < np.minimum(h, l) - 1e-3):.2f}% | {100 * np.mean(vt > l + 1e-3):.2f}% | "
              f"{vt.max():.3f} ({float(np.max(lifted_value(grid, xs, i, system))):.3f}) |")
    wide = widened_dims(system, grid)
    if wide:  # a grid beyond the box: are the value's errors where the box cut the game off (its faces)?
        names = ", ".join(system.state_names[i] for i in wide)
        print(f"\n| tau s | depth in the box along {names} | share of box | V and V_grid disagree | V only | "
              f"V_grid only |\n|---:|---|---:|---:|---:|---:|")
        for i in sorted({len(grid.taus) // 3, 2 * len(grid.taus) // 3, len(grid.taus) - 1}):
            tau = float(grid.taus[i])
            vt = np.asarray(tv.value(xs, jnp.full(xs.shape[0], tau, jnp.float32)))
            for band in disagreement_by_depth(system, np.asarray(xs), wide, vt,
                                              np.asarray(lifted_value(grid, xs, i, system))):
                print(f"| {tau:g} | {band['depth'][0]:.2f}-{band['depth'][1]:.2f} | "
                      f"{100 * band['share_of_samples']:.1f}% | {fmt_share(band['disagree'])} | "
                      f"{fmt_share(band['only_first'])} | {fmt_share(band['only_second'])} |")


def grid_players(system, grid):
    """The grid value's ``u*`` and ``d*``: from the gradient of ``V_grid(x, T - t)`` (multilinear in x, linear in
    tau between the stored times), the time-to-go left in a game of the system's horizon T."""
    import jax
    import jax.numpy as jnp

    from madr import policies as P

    T = float(system.horizon)
    grad_one = jax.grad(P.grid_time_value(system, grid), argnums=0)

    def player(side):
        def grad_fn(xs, t):
            tau = jnp.clip(T - t, 0.0, T)
            return jax.vmap(lambda x: grad_one(x, tau))(xs)
        return P.gradient_policy(system, grad_fn, side)

    return player("evader"), player("pursuer")


def grid_closed_loop(system, grid, n: int, seed: int, dt: float) -> dict:
    """The grid's own closed loop: its ``u*`` against its own ``d*`` (``grid_players``), RK4 with inputs held
    for ``dt`` over the horizon, from ``n`` uniform box states with ``V_grid(x, T) > 0`` (seeded), scored as
    ``madr evaluate safety`` scores a value's (``rollout_outcome``): the share that enters the target with the
    failure set never touched (reach-avoid), how the others failed, the same from starts deeper inside, and the share
    of rollouts that left the grid's domain on a non-periodic axis outside the failure set (where the grid clamps
    its states, so its gradient is not the value's) with the success of those that did not. Returns
    the record's fields and, under ``_x0`` / ``_ok``, the starts and which succeeded."""
    import jax
    import jax.numpy as jnp

    from madr.batching import map_chunks
    from madr.evaluate.brt import check_grid_matches
    from madr.evaluate.safety import inside_margin_rates, positive_states
    from madr.grid import is_lifted, lifted_value
    from madr.rollout import rollout_outcome

    check_grid_matches(system, grid)
    if is_lifted(grid):
        raise ValueError("grid-loop plays on the grid's own state: a lifted grid (of a reduction) is not supported")
    T = float(system.horizon)
    if abs(float(grid.taus[-1]) - T) > 1e-6:
        raise ValueError(f"the grid stores times-to-go up to {float(grid.taus[-1]):g} s, the game lasts {T:g} s")
    at_T = jax.jit(lambda xs: lifted_value(grid, xs, -1, system))
    x0, v0, share = positive_states(system, at_T, n, seed, what="states with V_grid > 0")
    players = grid_players(system, grid)
    # Whether the rollout left the grid's domain on a non-periodic axis (there the grid clamps its states).
    lo, hi = (jnp.asarray([a[k] for a in grid.axes], jnp.float32) for k in (0, -1))
    free = jnp.asarray([i not in grid.periodic for i in range(len(grid.axes))])
    on_grid = lambda x: ~jnp.any(((x < lo - 1e-6) | (x > hi + 1e-6)) & free, axis=1)
    run = rollout_outcome(system, *players, T, dt, grid.objective, domain=on_grid)
    columns = lambda part: np.column_stack([np.asarray(a, np.float64) for a in run(jnp.asarray(part, jnp.float32))])
    payoff, first, left = map_chunks(columns, x0, n, jit=False).T
    finite, ok, left = np.isfinite(payoff), payoff > 0, left > 0
    failed = finite & ~ok
    return {"n": n, "dt": dt, "starts": "V_grid > 0 (uniform in the box)", "grid_set_share": share,
            "success_rate": float(ok.mean()), "nonfinite": int((~finite).sum()),
            "failed_failure_set_first": float(np.mean(failed & (first > 0))),
            "failed_target_not_reached": float(np.mean(failed & ~(first > 0))),
            "left_grid_domain": float(left.mean()), "failed_and_left_grid_domain": float(np.mean(~ok & left)),
            "success_rate_in_grid_domain": float(np.mean(ok[~left])) if (~left).any() else None,
            "inside_margins": inside_margin_rates(v0, ok),
            "_x0": x0, "_ok": ok}


def grid_loop(args) -> None:
    """``grid_closed_loop`` for each ``--dt`` and seed, stored in ``reach_avoid_grid_loop.json``."""
    from madr.systems.registry import make_system

    if args.n < 1 or not all(dt > 0 for dt in args.dt):
        sys.exit(f"--n must be >= 1 (closed-loop rollouts) and each --dt > 0 [s]; got --n {args.n} --dt "
                 f"{' '.join(map(str, args.dt))}")
    system = make_system(args.system)
    grid, points, domain = grid_of(system, args.grid, args.grid_points)
    for dt in args.dt:
        for seed in args.seeds:
            t0 = time.perf_counter()
            try:
                loop = grid_closed_loop(system, grid, args.n, seed, dt)
            except ValueError as e:
                sys.exit(str(e))
            rec = {"system": args.system, "objective": grid.objective, "grid_points": points, "grid_domain": domain,
                   "seed": seed, **{k: v for k, v in loop.items() if not k.startswith("_")},
                   "wall_s": round(time.perf_counter() - t0, 1),
                   "command": " ".join(["benchmarks/reach_avoid_oracle.py", *sys.argv[1:]]), **provenance()}
            store(GRID_LOOP, rec, ("system", "objective", "grid_points", "grid_domain", "seed", "n", "dt"))
            deep = ", ".join(f"{100 * d['success_rate']:.2f}% from V_grid > {d['margin']:g}"
                             for d in rec["inside_margins"] if d["success_rate"] is not None)
            print(f"{args.system} grid {points} dt {dt:g} seed {seed}: success {100 * rec['success_rate']:.2f}% "
                  f"(failure set first {100 * rec['failed_failure_set_first']:.2f}%, target not reached "
                  f"{100 * rec['failed_target_not_reached']:.2f}%, non-finite {rec['nonfinite']}); {deep}; left the grid's "
                  f"domain {100 * rec['left_grid_domain']:.2f}% (failed after: {100 * rec['failed_and_left_grid_domain']:.2f}%), "
                  f"success of the rest {fmt_share(rec['success_rate_in_grid_domain'])}; "
                  f"{rec['wall_s']:.0f} s", flush=True)


def grid_of(system, path, points, objective=None):
    """The grid at ``path`` (``--grid``) or the harness's box grid of ``points`` (``--grid-points``), with its
    record fields: ``grid_points`` (one count, or one per dimension) and ``grid_domain`` (None where the grid
    covers the sampling box, else its ``lo`` / ``hi``). A grid of another game (or, where ``objective`` is
    given, of another objective) is refused in one line."""
    from madr.evaluate.brt import check_grid_matches
    from madr.grid import GridSolution

    if (path is None) == (points is None):
        sys.exit("give --grid FILE or --grid-points N (the harness's grid runs/reach_avoid/<system>_grid<N>.npz)")
    grid = GridSolution.load(path or grid_path(system.name, points))
    try:
        check_grid_matches(system, grid, objective)
    except ValueError as e:
        sys.exit(f"{path or points}: {e}")
    shape = [len(a) for a in grid.axes]
    lo, hi = np.asarray(grid.settings["domain_lo"]), np.asarray(grid.settings["domain_hi"])
    box = system.sampling_box
    free = np.array([i not in system.angle_dims for i in range(system.state_dim)])
    same = np.allclose(lo[free], box.lo[free], atol=1e-6) and np.allclose(hi[free], box.hi[free], atol=1e-6)
    return (grid, shape[0] if len(set(shape)) == 1 else shape,
            None if same else {"lo": lo.tolist(), "hi": hi.tolist()})


def widened_dims(system, grid) -> list[int]:
    """The non-angle dimensions on which ``grid``'s domain reaches beyond the system's sampling box."""
    box, lo, hi = system.sampling_box, grid.settings["domain_lo"], grid.settings["domain_hi"]
    return [i for i in range(system.state_dim) if i not in system.angle_dims
            and (lo[i] < box.lo[i] - 1e-6 or hi[i] > box.hi[i] + 1e-6)]


DEPTH_BANDS = ((0.0, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 1.0 + 1e-9))


def disagreement_by_depth(system, x, dims, a, b) -> list[dict]:
    """Where two values ``a``, ``b`` at box states ``x`` (B, n) disagree on the sign, by depth in the box along
    ``dims``: depth 0 on a face of the box, 1 at its centre (the least over ``dims``; all states in the last band
    where ``dims`` is empty). Per band: its share of the states, the share where the two disagree, and the
    shares where only ``a`` or only ``b`` is positive."""
    box = system.sampling_box
    depth = (np.min([1 - np.abs(x[:, i] - box.center[i]) / box.half_width[i] for i in dims], axis=0) if dims
             else np.ones(len(x)))
    pa, pb = a > 0, b > 0
    share = lambda m, sel: float(np.mean(m[sel])) if sel.any() else None
    bands = []
    for d0, d1 in DEPTH_BANDS:
        sel = (depth >= d0) & (depth < d1)
        bands.append({"depth": [round(d0, 4), round(min(d1, 1.0), 4)], "share_of_samples": float(np.mean(sel)),
                      "disagree": share(pa != pb, sel), "only_first": share(pa & ~pb, sel),
                      "only_second": share(pb & ~pa, sel)})
    return bands


def compare_grids(system, grid, ref, samples: int) -> dict:
    """``grid`` against ``ref`` (two grids of the system's game, same objective and stored times) on ``samples``
    uniform box states (seed 0): IOU of the sets ``V > 0`` at tau = T and at every stored time, the share only
    one calls winnable, and the disagreement by depth in the box along the dimensions ``ref``'s domain widens
    (0 at the box's edge, 1 at its centre; all samples in the last band where none is widened)."""
    import jax
    import jax.numpy as jnp

    from madr.evaluate.brt import set_metrics
    from madr.grid import lifted_value

    same_taus = len(grid.taus) == len(ref.taus) and np.allclose(grid.taus, ref.taus)
    if grid.objective != ref.objective or not same_taus:
        raise ValueError(f"the reference solves {ref.objective} at times-to-go {np.round(ref.taus, 3).tolist()}, "
                         f"the grid {grid.objective} at {np.round(grid.taus, 3).tolist()}: not comparable")
    xs = jnp.asarray(system.sample_states(jax.random.PRNGKey(0), samples))
    by_tau = {}
    for i, tau in enumerate(np.asarray(grid.taus)):
        if i == 0:
            continue
        a, b = (np.asarray(lifted_value(g, xs, i, system)) for g in (grid, ref))
        m = set_metrics(a, b)
        by_tau[f"{tau:.2f}"] = round(m["iou"], 5)
    wide = widened_dims(system, ref)
    bands = disagreement_by_depth(system, np.asarray(xs), wide, a, b)
    return {"widened": [system.state_names[i] for i in wide], "samples": samples, "iou": m["iou"],
            "grid_only": m["false_safe"], "reference_only": m["false_unsafe"],
            "grid_set_share": 1.0 - m["learned_unsafe_volume"], "reference_set_share": 1.0 - m["grid_unsafe_volume"],
            "iou_by_tau": by_tau, "disagree_by_depth": bands}


def grid_compare(args) -> None:
    """``compare_grids`` of the box grid and ``--reference``, stored in ``reach_avoid_grid_domain.json``."""
    from madr.systems.registry import make_system

    if args.samples < 1:
        sys.exit(f"--samples must be >= 1 (uniform box states), got {args.samples}")
    system = make_system(args.system)
    grid, points, domain = grid_of(system, None, args.grid_points)
    ref, ref_points, ref_domain = grid_of(system, args.reference, None)
    try:
        c = compare_grids(system, grid, ref, args.samples)
    except ValueError as e:
        sys.exit(f"--reference: {e}")
    rec = {"system": args.system, "objective": grid.objective, "grid_points": points, "grid_domain": domain,
           "reference": Path(args.reference).name, "reference_points": ref_points, "reference_domain": ref_domain,
           **c, "command": " ".join(["benchmarks/reach_avoid_oracle.py", *sys.argv[1:]]), **provenance()}
    store(GRID_DOMAIN, rec, ("system", "objective", "grid_points", "grid_domain", "reference_points",
                             "reference_domain", "samples"))
    print(f"{args.system}: grid {points} against {rec['reference']} ({', '.join(c['widened']) or 'no dimension'} "
          f"widened) on {args.samples:,} box samples: IOU {c['iou']:.4f} at tau = T "
          f"({', '.join(f'{k}: {v:.4f}' for k, v in c['iou_by_tau'].items())}); winnable for the grid only "
          f"{fmt_share(c['grid_only'])}, for the reference only {fmt_share(c['reference_only'])}; disagreement "
          f"by depth in the box {', '.join(fmt_share(d['disagree']) for d in c['disagree_by_depth'])} (edge to "
          f"centre)", flush=True)


def fmt_share(x) -> str:
    """A share as a percentage, ``-`` where there is none."""
    return "-" if x is None else f"{100 * x:.2f}%"


def _grid_compare_arguments(p) -> None:
    p.add_argument("--system", required=True, help="dubins_goal3d or double_integrator_goal4d")
    p.add_argument("--grid-points", type=int, required=True, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--reference", required=True, help="a grid file of the same game (e.g. on a wider domain)")
    p.add_argument("--samples", type=int, default=200_000, help="uniform box samples (seed 0)")


def _grid_loop_arguments(p) -> None:
    p.add_argument("--system", required=True, help="dubins_goal3d or double_integrator_goal4d")
    p.add_argument("--grid-points", type=int, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--grid", help="or a grid file of the same game (e.g. on a wider domain, madr grid --bounds)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds of the start states")
    p.add_argument("--n", type=int, default=5000, help="closed-loop rollouts per seed, from uniform states with "
                   "V_grid(x, T) > 0")
    p.add_argument("--dt", type=float, nargs="+", default=[0.01], help="closed-loop time steps [s] (each is a run)")


def _errors_arguments(p) -> None:
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--grid-points", type=int, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--grid", help="or a grid file of the same game (on a wider domain: adds the errors by depth "
                   "in the box along the widened dimensions)")
    p.add_argument("--samples", type=int, default=100_000, help="uniform box samples")


def _labels_arguments(p) -> None:
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--grid-points", type=int, required=True, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--mpc", nargs="+", default=["10x0.05:50:5"], help="HxDT:N:K settings")
    p.add_argument("--starts", type=int, default=300, help="uniform start states per perspective")
    p.add_argument("--seed", type=int, default=5, help="seed of the starts and the searches")
    p.add_argument("--near", type=float, default=0.2,
                   help="only labels with |V_grid| < this (near the set's edge) are scored")
    p.add_argument("--warm-start", choices=("centre", "policy"), default="centre",
                   help="the search's first nominal (madr.mpc's warm_start)")
    p.add_argument("--opponent-time", choices=("curriculum", "remaining"),
                   help="the opponent's gradient at tau_c (= T) or at the remaining time (default: the run's)")


def _label_pairs_arguments(p) -> None:
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--grid-points", type=int, required=True, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--mpc", default="30x0.1:100:10", help="the search, HxDT:N:K")
    p.add_argument("--starts", type=int, default=3000, help="uniform start states (both perspectives label each)")
    p.add_argument("--seed", type=int, default=7, help="seed of the starts (the searches: seed + 1)")
    p.add_argument("--near", type=float, nargs="+", default=[0.2, 0.05],
                   help="bands |V_grid| < each (near the set's edge), beside all states")
    p.add_argument("--warm-start", choices=("centre", "policy"), default="policy",
                   help="the search's first nominal (madr.mpc's warm_start)")
    p.add_argument("--opponent-time", choices=("curriculum", "remaining"),
                   help="the opponent's gradient at tau_c (= T) or at the remaining time (default: the run's)")


def _run_arguments(p) -> None:
    p.add_argument("--system", required=True, help="dubins_goal3d or double_integrator_goal4d")
    p.add_argument("--grid-points", type=int, required=True, help="the grid runs/reach_avoid/<system>_grid<N>.npz")
    p.add_argument("--budget", default="hold", help="the preset (a reach_avoid.py budget)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds")
    p.add_argument("--modes", nargs="+", default=["pde+oracle", "oracle"],
                   help="pde+oracle (the PDE loss and exact grid labels) and/or oracle (the labels alone)")
    p.add_argument("--steps", type=int, help="override the preset's steps, curriculum scaled alike (recorded as "
                   "budget <budget>-<steps>steps)")
    p.add_argument("--label-batch", type=int, default=2048, help="labelled states per step")
    p.add_argument("--label-pool", type=int, help="labels from a fixed pool of this many (state, stored time) pairs "
                   "instead of fresh states every step (a fixed dataset's coverage)")
    p.add_argument("--samples", type=int, default=200_000, help="uniform box samples for the IOU (seed 0)")
    p.add_argument("--n", type=int, default=5000, help="closed-loop rollouts (the value's u* against its own d*) "
                   "from states both the value and the grid call reach-avoid-able, seeded by the training seed; "
                   "0: none")
    p.add_argument("--dt", type=float, default=0.01, help="closed-loop time step [s]")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="a config override, as madr train's --set (repeatable); needs --variant")
    p.add_argument("--variant", default="", help="the overrides' name: the budget is recorded as BUDGET+VARIANT")


def main() -> None:
    subcommands(__doc__, {"run": (run, _run_arguments), "table": (table, None), "labels": (labels, _labels_arguments),
                           "label-pairs": (label_pairs, _label_pairs_arguments),
                           "errors": (errors, _errors_arguments), "grid-loop": (grid_loop, _grid_loop_arguments),
                           "grid-compare": (grid_compare, _grid_compare_arguments)})


if __name__ == "__main__":
    main()
