"""Command line: ``madr systems | train | grid | evaluate brt|safety | matchup | plot brt|game|training``.

Errors a user can fix (bad config, unknown system, run directory conflicts,
divergence) print one line starting with ``madr: error:`` and exit 2 (usage)
or 1 (run failure); no traceback.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml


def _parse_set(items: list[str]) -> dict:
    from madr.training.config import ConfigError

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"expected FIELD=VALUE (e.g. train.lr=1e-4 or extent=2.5), got {item!r}")
        key, raw = item.split("=", 1)
        out[key.strip()] = yaml.safe_load(raw)
    return out


def cmd_systems(args) -> int:
    from madr.systems import SYSTEMS, make_system
    from madr.training.config import available_presets

    rows = []
    for name in sorted(SYSTEMS):
        s = make_system(name)
        rows.append((name, str(s.state_dim), str(s.control_dim), str(s.disturbance_dim), f"{s.horizon:g}",
                     ",".join(available_presets(name)) or "-"))
    head = ("system", "state", "control", "disturbance", "horizon_s", "presets")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    for r in [head] + rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0


def cmd_train(args) -> int:
    from madr import parallel
    from madr.training import config as C
    from madr.training.trainer import train

    try:
        parallel.initialize(args.coordinator, args.num_processes, args.process_id)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    main_process = parallel.is_main_process()  # the others train silently
    args.quiet = args.quiet or not main_process

    overrides = _parse_set(args.set or [])
    isaacs = args.method == "isaacs"
    if args.steps is not None:
        overrides["isaacs.rounds" if isaacs else "train.steps"] = args.steps
    if args.seed is not None:
        overrides["train.seed"] = args.seed
    if args.objective is not None:
        overrides["objective"] = args.objective
    out = Path(args.out)
    if args.resume:
        cfg_file = out / "config.yaml"
        if not cfg_file.is_file():
            raise C.ConfigError(f"nothing to resume: {cfg_file} does not exist")
        cfg = C.config_from_dict(C.load_yaml(cfg_file))
        if cfg.system != args.system:
            raise C.ConfigError(f"--resume: {out} is a {cfg.system} run, not {args.system}")
    elif args.config:
        data = C.load_yaml(Path(args.config))
        data.setdefault("system", args.system)
        cfg = C.config_from_dict(data)
    else:
        cfg = C.load_preset(args.system, args.preset)
    if args.method != cfg.method:
        overrides["method"] = args.method
    if args.steps is not None and not args.resume and not isaacs and "train.curriculum_steps" not in overrides:
        # Keep the preset's curriculum shape: tau_max reaches T at the same fraction of the run.
        frac = min(1.0, cfg.train.curriculum_steps / cfg.train.steps)
        overrides["train.curriculum_steps"] = max(1, round(frac * args.steps))
    if overrides:
        cfg = C.apply_overrides(cfg, overrides)
    if not args.quiet and cfg.method == "isaacs":
        i = cfg.isaacs
        print(f"madr train {cfg.system} method=isaacs rounds={i.rounds} envs={i.envs}x{i.env_steps} steps of {i.dt:g} s "
              f"updates={i.updates}x{i.batch_size} critic={i.critic_depth}x{i.critic_width} "
              f"actors={i.actor_depth}x{i.actor_width} seed={cfg.train.seed} -> {out}", file=sys.stderr)
    elif not args.quiet:
        m, t = cfg.model, cfg.train
        print(f"madr train {cfg.system} method={cfg.method} objective={cfg.objective} "
              f"net={m.depth}x{m.width} batch={t.batch_size} steps={t.steps} lr={t.lr:g} seed={t.seed} -> {out}",
              file=sys.stderr)
    result = train(cfg, out, resume=args.resume, progress=not args.no_progress)
    if main_process:
        print(f"done: {result.steps} steps, final loss {result.final_loss:.4e}, wall {result.wall_s:.1f} s, "
              f"checkpoint {result.checkpoint}")
    return 0


def cmd_grid(args) -> int:
    import numpy as np

    from madr.grid import REDUCTIONS, solve_grid
    from madr.systems import make_system
    from madr.training import config as C

    name = args.system
    lifted = None
    if name in REDUCTIONS:
        lifted = name
        name, _ = REDUCTIONS[name]()
        print(f"{args.system}: solving the exact reduction {name} (walls ignored: the relative game is wall-free)",
              file=sys.stderr)
    params = _parse_set(args.param or [])
    try:
        system = make_system(name, **params)
    except (ValueError, TypeError) as exc:
        raise C.ConfigError(str(exc)) from None
    if args.grid < 5:
        raise C.ConfigError(f"--grid must be >= 5 points per dimension, got {args.grid}")
    if args.times < 2:
        raise C.ConfigError(f"--times must be >= 2, got {args.times}")
    horizon = args.horizon if args.horizon is not None else system.horizon
    if horizon <= 0:
        raise C.ConfigError(f"--horizon must be > 0 seconds, got {horizon}")
    taus = np.linspace(0.0, horizon, args.times)
    try:
        sol = solve_grid(system, args.grid, taus, objective=args.objective, accuracy=args.accuracy,
                         progress=not args.no_progress)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    if lifted:
        sol.settings["lifted_from"] = lifted
    sol.save(args.out)
    import resource

    cells = int(np.prod(sol.values.shape[1:]))
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"grid {name}: {sol.settings['shape']} ({cells:,} cells), {len(taus)} times to tau={horizon:g} s, "
          f"{args.objective}, accuracy={args.accuracy}: solved in {sol.settings['solve_s']:.1f} s, "
          f"values {sol.values.nbytes / 2**20:.1f} MB, peak process memory {peak_mb:,.0f} MB -> {args.out}")
    return 0


def _load_run_and_grid(args):
    from madr.grid import GridSolution
    from madr.training import config as C
    from madr.training.trainer import load_value

    if not Path(args.grid).is_file():
        raise C.ConfigError(f"--grid {args.grid} does not exist (make one with `madr grid SYSTEM --out FILE.npz`)")
    return load_value(args.run), GridSolution.load(args.grid)


def cmd_evaluate_brt(args) -> int:
    import json

    from madr.evaluate.brt import brt_metrics
    from madr.training import config as C

    trained, grid = _load_run_and_grid(args)
    try:
        m = brt_metrics(trained, grid, tau=args.tau, n_xy=args.n_xy, n_psi=args.n_psi, n_samples=args.samples)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    if args.json:
        print(json.dumps(m, indent=2))
        return 0
    print(f"{trained.system.name} at time-to-go {m['tau']:g} s; {m['region']}, resolution {m['resolution']}")
    print("| metric | value |")
    print("|---|---:|")
    for key in ("grid_unsafe_volume", "learned_unsafe_volume", "false_safe", "false_unsafe"):
        print(f"| {key} | {100 * m[key]:.2f}% |")
    for key in ("iou", "iou_unsafe"):
        print(f"| {key} | {m[key]:.4f} |")
    return 0


def cmd_plot_game(args) -> int:
    from madr.evaluate import matchup as Mt
    from madr.plots import plot_games

    system, evaders, pursuers, x0, _, duration = _matchup_setup(args)
    _, results = Mt.play_matchups(system, evaders, pursuers, x0, duration, args.dt, progress=not args.no_progress)
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    print(plot_games(results, system, path, n_show=args.n))
    return 0


def cmd_evaluate_safety(args) -> int:
    import json

    from madr.evaluate.safety import safety_metrics
    from madr.plots import plot_cost_error
    from madr.training import config as C
    from madr.training.trainer import load_value

    if args.n < 1 or args.dt <= 0:
        raise C.ConfigError(f"--n must be >= 1 and --dt > 0, got {args.n}, {args.dt}")
    trained = load_value(args.run)
    try:
        m = safety_metrics(trained, n=args.n, seed=args.seed, dt=args.dt, disturbance=args.disturbance)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    errors = m.pop("_errors")
    run_dir = Path(args.run) if Path(args.run).is_dir() else Path(args.run).parent
    png = plot_cost_error(errors, run_dir / "cost_error.png",
                          f"{trained.system.name}: safe rate {100 * m['safe_rate']:.1f}% of {m['n']:,}")
    m["histogram"] = str(png)
    if args.json:
        print(json.dumps(m, indent=2))
        return 0
    print(f"{trained.system.name} ({trained.config.method}), {m['n']:,} rollouts from V > 0, dt {m['dt']} s, "
          f"disturbance = {m['disturbance']}")
    print("| metric | value |")
    print("|---|---:|")
    print(f"| sampling box the value calls safe (V > 0) | {100 * m['claimed_safe_fraction']:.2f}% |")
    print(f"| safe rate | {100 * m['safe_rate']:.2f}% |")
    print(f"| safety overestimated (min l < V) | {100 * m['overestimated']:.2f}% |")
    print(f"| cost error mean / median / 5th pct | {m['cost_error_mean']:+.3f} / {m['cost_error_median']:+.3f} / "
          f"{m['cost_error_p05']:+.3f} |")
    if m.get("high_speed_n"):
        print(f"| high-speed subset (|v| >= 3, towards the pillar), n = {m['high_speed_n']} | "
              f"{100 * m['high_speed_safe_rate']:.2f}% |")
    print(f"histogram: {png}")
    return 0


def cmd_plot_training(args) -> int:
    from madr.plots import plot_training
    from madr.training import config as C

    run = Path(args.run)
    if not (run / "metrics.jsonl").is_file():
        raise C.ConfigError(f"{run} has no metrics.jsonl (a run directory from `madr train`)")
    out = Path(args.out) if args.out else run / "training.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        print(plot_training(run, out))
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    return 0


def cmd_plot_brt(args) -> int:
    from madr.plots import plot_brt

    trained, grid = _load_run_and_grid(args)
    out = Path(args.out) if args.out else Path(args.run) / "plots"
    for path in plot_brt(trained, grid, out):
        print(path)
    return 0


PLAYERS = ("dp", "dp-walls", "madr", "mpc", "vanilla", "isaacs", "madr-follow", "online-mpc", "zero", "random")


def _resolve_players(names, side, system, grid, runs, args):
    from madr import policies as P
    from madr.training import config as C

    def run_for(method, objective="avoid"):
        for tv in runs:
            if tv.config.method == method and tv.config.objective == objective:
                return tv
        have = ", ".join(f"{tv.config.method}/{tv.config.objective}" for tv in runs) or "none"
        raise C.ConfigError(f"player {method} needs a run with method {method} and objective {objective} in --runs "
                            f"(have: {have})")

    out = {}
    for name in names:
        if name in ("dp", "dp-walls"):
            if grid is None:
                raise C.ConfigError(f"player {name} needs --grid")
            out[name] = P.grid_player(system, grid, side, walls=name == "dp-walls")
        elif name in ("madr", "mpc", "vanilla", "isaacs"):
            out[name] = P.value_player(run_for(name), side)
        elif name == "madr-follow":
            if side != "pursuer":
                raise C.ConfigError("madr-follow is a pursuer")
            follow = next((tv for tv in runs if tv.config.objective == "follow"), None)
            if follow is None:
                raise C.ConfigError("player madr-follow needs a run with objective follow in --runs")
            out[name] = P.follow_pursuer(system, run_for("madr"), follow, args.eps)
        elif name == "online-mpc":
            src = next((tv for tv in runs if tv.config.objective == "avoid" and hasattr(tv, "model")), None)
            if src is None:
                raise C.ConfigError("player online-mpc needs a learned-value avoid run (not isaacs) in --runs")
            out[name] = P.mpc_player(src, side, dt=args.dt)
            print(f"online-mpc ({side}): {out[name].budget} value gradients per state per step, from the "
                  f"{src.config.method} run", file=sys.stderr)
        elif name == "zero":
            out[name] = P.constant_player(system, side)
        elif name == "random":
            out[name] = P.random_player(system, side, args.seed, args.dt)
        else:
            raise C.ConfigError(f"unknown player {name!r} (allowed: {', '.join(PLAYERS)})")
    return out


def _matchup_setup(args):
    from madr.evaluate import matchup as Mt
    from madr.grid import GridSolution
    from madr.systems import make_system
    from madr.training import config as C
    from madr.training.trainer import load_value

    try:
        system = make_system(args.system)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    if getattr(system, "arena", None) is None:
        raise C.ConfigError(f"matchup needs a pursuit-evasion game with an arena (dubins6d); {system.name} is not one")
    grid = GridSolution.load(args.grid) if args.grid else None
    runs = [load_value(r) for r in (args.runs or [])]
    for tv in runs:
        if tv.system.name != system.name:
            raise C.ConfigError(f"run {tv.config.system} does not match system {system.name}")
    evaders = _resolve_players(args.evaders.split(","), "evader", system, grid, runs, args)
    pursuers = _resolve_players(args.pursuers.split(","), "pursuer", system, grid, runs, args)
    initial = args.initial or ("near" if system.name.startswith("dubins") else "random")
    if initial == "near":
        if grid is None or not system.name.startswith("dubins"):
            raise C.ConfigError("--initial near (0 < V_DP < 0.1) needs a Dubins game and --grid")
        x0 = Mt.dubins_initial_states(system, grid, args.n, args.seed)
        which = f"{args.n} initial states with 0 < V_DP < 0.1"
    elif initial == "random":
        x0 = Mt.random_initial_states(system, args.n, args.seed)
        which = f"{args.n} random initial states, both players in the arena, not captured"
    else:
        if not system.name.startswith("dubins"):
            raise C.ConfigError("--initial far is for Dubins games")
        x0 = Mt.far_initial_states(system, args.n, args.seed)
        which = f"{args.n} initial states with the cars >= 3 m apart"
    duration = args.duration if args.duration is not None else system.horizon
    return system, evaders, pursuers, x0, which, duration


def cmd_matchup(args) -> int:
    import json

    from madr.evaluate import matchup as Mt
    from madr.plots import plot_games, plot_heatmap

    system, evaders, pursuers, x0, which, duration = _matchup_setup(args)
    table, results = Mt.play_matchups(system, evaders, pursuers, x0, duration, args.dt, progress=not args.no_progress)
    out = Path(args.out)
    Mt.write_tables(table, out)
    plot_heatmap(table, out / "capture_rate.png",
                    f"{system.name}: capture rate (%), n = {args.n}, {duration:g} s")
    plot_games(results, system, out / "games.png")
    if args.json:
        print(json.dumps({"capture_rate": table["capture_rate"], "time_to_capture": table["time_to_capture"]},
                         indent=2))
    else:
        print(f"capture rate (%), {which}, {duration:g} s, dt {args.dt}")
        print(Mt.table_markdown(table, "capture_rate", ".0f"))
        print("\nmean time to capture (s), over captured runs")
        print(Mt.table_markdown(table, "time_to_capture", ".2f"))
        print(f"\ntables, heatmap and trajectories in {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from madr.training.config import METHODS, PRESETS

    p = argparse.ArgumentParser(prog="madr", description="MPC-guided adversarial DeepReach (HJI reachability).")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("systems", help="list systems with dimensions, horizons and presets")
    s.set_defaults(func=cmd_systems)

    t = sub.add_parser("train", help="train a value function")
    t.add_argument("system")
    t.add_argument("--method", default="vanilla", choices=METHODS)
    t.add_argument("--preset", default="quick", choices=PRESETS)
    t.add_argument("--config", help="a YAML config file instead of a preset")
    t.add_argument("--out", required=True, help="run directory (config.yaml, metrics.jsonl, checkpoint_*.npz)")
    t.add_argument("--steps", type=int, help="total steps (isaacs: rounds); the curriculum keeps its share of the run")
    t.add_argument("--seed", type=int)
    t.add_argument("--objective", choices=("avoid", "follow"))
    t.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override a config field, e.g. train.lr=1e-4")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument("--quiet", action="store_true")
    t.add_argument("--coordinator", metavar="HOST:PORT", help="jax.distributed coordinator (process 0's address); "
                   "with --num-processes and --process-id. Default: detect Slurm/Open MPI, else one process")
    t.add_argument("--num-processes", type=int)
    t.add_argument("--process-id", type=int)
    t.set_defaults(func=cmd_train)

    g = sub.add_parser("grid", help="ground truth by grid dynamic programming (hj_reachability)")
    g.add_argument("system")
    g.add_argument("--grid", type=int, default=101, help="points per state dimension")
    g.add_argument("--out", required=True, help="output .npz (axes, taus, values, settings)")
    g.add_argument("--objective", default="avoid", choices=("avoid", "follow"))
    g.add_argument("--times", type=int, default=11, help="stored times-to-go, evenly spaced from 0 to the horizon")
    g.add_argument("--horizon", type=float, help="seconds (default: the system's)")
    g.add_argument("--accuracy", default="very_high", choices=("low", "medium", "high", "very_high"))
    g.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="system constructor argument, e.g. extent=2.5 or speed=0.6")
    g.add_argument("--no-progress", action="store_true")
    g.set_defaults(func=cmd_grid)

    e = sub.add_parser("evaluate", help="evaluate a trained run")
    esub = e.add_subparsers(dest="what", required=True)
    eb = esub.add_parser("brt", help="unsafe volumes and IOU against a grid solution")
    eb.add_argument("run", help="run directory or checkpoint file")
    eb.add_argument("--grid", required=True, help="a `madr grid` .npz")
    eb.add_argument("--tau", type=float, help="time-to-go in seconds (default: the grid's last)")
    eb.add_argument("--n-xy", type=int, default=121, help="Dubins slice: points per relative position axis")
    eb.add_argument("--n-psi", type=int, default=72, help="Dubins slice: relative headings")
    eb.add_argument("--samples", type=int, default=200_000, help="other systems: uniform samples of the box")
    eb.add_argument("--json", action="store_true")
    eb.set_defaults(func=cmd_evaluate_brt)
    es = esub.add_parser("safety", help="safe rate and cost error of rollouts from states the value calls safe")
    es.add_argument("run", help="run directory or checkpoint file")
    es.add_argument("--n", type=int, default=100_000)
    es.add_argument("--seed", type=int, default=0)
    es.add_argument("--dt", type=float, default=0.005)
    es.add_argument("--disturbance", default="value", choices=("value", "mpc"))
    es.add_argument("--json", action="store_true")
    es.set_defaults(func=cmd_evaluate_safety)

    mt = sub.add_parser("matchup", help="capture-rate and time-to-capture tables for evader/pursuer pairings")
    _matchup_arguments(mt)
    mt.add_argument("--out", default="runs/matchup")
    mt.add_argument("--json", action="store_true")
    mt.set_defaults(func=cmd_matchup)

    pl = sub.add_parser("plot", help="figures")
    psub = pl.add_subparsers(dest="what", required=True)
    pg = psub.add_parser("game", help="both players' paths for a few initial states, one panel per pairing")
    _matchup_arguments(pg, n_default=3)
    pg.add_argument("--out", default="runs/games.png", help="PNG path")
    pg.set_defaults(func=cmd_plot_game)
    pt = psub.add_parser("training", help="training curves of a run (losses, curriculum; ISAACS: leaderboard)")
    pt.add_argument("run")
    pt.add_argument("--out", help="PNG path (default: RUN/training.png)")
    pt.set_defaults(func=cmd_plot_training)
    pb = psub.add_parser("brt", help="zero-level sets, learned against grid, on 2D slices")
    pb.add_argument("run")
    pb.add_argument("--grid", required=True)
    pb.add_argument("--out", help="folder for the PNGs (default: RUN/plots)")
    pb.set_defaults(func=cmd_plot_brt)
    return p


def _matchup_arguments(mt, n_default: int = 100):
    mt.add_argument("system")
    mt.add_argument("--evaders", default="dp,madr,vanilla", help=f"comma list of {', '.join(PLAYERS)}")
    mt.add_argument("--pursuers", default="dp,madr-follow,madr,vanilla")
    mt.add_argument("--grid", help="a `madr grid` .npz (dp players and initial states)")
    mt.add_argument("--runs", nargs="*", help="run directories; players are found by their method and objective")
    mt.add_argument("--n", type=int, default=n_default)
    mt.add_argument("--seed", type=int, default=0)
    mt.add_argument("--duration", type=float, help="seconds (default: the system's horizon; longer games keep the "
                    "stationary full-horizon policies)")
    mt.add_argument("--initial", choices=("near", "far", "random"),
                    help="near: 0 < V_DP < 0.1 (Dubins protocol, default there); far: cars >= 3 m apart (long games); "
                         "random: uniform, both in the arena, not captured (default otherwise, e.g. drone20d)")
    mt.add_argument("--dt", type=float, default=0.05)
    mt.add_argument("--eps", type=float, default=0.02, help="MADR-FOLLOW switch threshold")
    mt.add_argument("--no-progress", action="store_true")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from madr.training.config import ConfigError
    from madr.training.trainer import RunDirError, TrainingDiverged

    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"madr: error: {str(exc).removeprefix('config error: ')}", file=sys.stderr)
        return 2
    except (RunDirError, TrainingDiverged) as exc:
        print(f"madr: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("madr: interrupted; the newest checkpoint is intact, continue with --resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
