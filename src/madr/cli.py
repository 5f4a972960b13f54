"""Command line: ``madr systems | train | grid | evaluate brt|safety|filter | verify | matchup | plot brt|game|training``.

The CLI parses, calls library functions and prints. SYSTEM is a system spec
(a name, an entry point of the ``madr.systems`` group, or an import path
``package.module:factory``; for an import path typed on this command line the
current directory is searched last for the module). Files are data: a run or
a grid that records an import path is opened only with ``--system SPEC``
typed by the user; nothing a file names is imported otherwise. Errors a user
can fix print one line starting with ``madr: error:``: exit 2 for a request that cannot be carried out (bad config or arguments, unknown
system, run-directory conflicts, unreadable files, games that differ), 1 for
a run that failed (divergence, out of memory); a traceback only for bugs.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
from pathlib import Path

from madr.files import json_text
from madr.learned import require_learned_value

OBJECTIVE_NAMES = ("avoid", "follow", "reach", "reach_avoid")  # madr.objectives.OBJECTIVES (tested equal)


def _warn(message: str) -> None:
    print(f"madr: warning: {message}", file=sys.stderr)


def _figure(make, *a, **kw):
    """A figure's path, or None with a one-line warning when it cannot be drawn or written: a figure failing
    never throws away the results it shows (those are written first)."""
    from madr.evaluate.figures import try_figure

    return try_figure(make, *a, warn=_warn, **kw)


@contextlib.contextmanager
def _flags(names: str, quoted: str = "", **flags):
    """A library ``ValueError`` raised inside as the CLI's one-line error: of the parameters ``names``
    (space-separated), the one its message starts with and each it names in backquotes become their flags
    (``--`` and the name with ``-`` for ``_``; ``flags``: parameter -> flag for others); of ``quoted``, only
    those in backquotes (a message that starts with the word is another's: ``grid is for ...``)."""
    from madr.training.config import ConfigError

    try:
        yield
    except ValueError as exc:
        raise ConfigError(_flag_names(str(exc), names, quoted, **flags)) from None


def _flag_names(msg: str, names: str, quoted: str = "", **flags) -> str:
    """``msg`` with parameter names as flags (the rules of ``_flags``)."""
    import re

    known = {n: "--" + n.replace("_", "-") for n in f"{names} {quoted}".split()} | flags
    lead = {k: v for k, v in known.items() if k not in quoted.split()}
    msg = re.sub(r"`(\w+)`", lambda m: known.get(m.group(1), m.group(0)), msg)
    return re.sub(r"^(\w+)(?=[ :=])", lambda m: lead.get(m.group(1), m.group(0)), msg)


SYSTEM_CARD_USES = {"parameters": "--param NAME=V in madr train and madr grid", "brt_panels": "plot brt",
                    "initial_states": "matchup --initial", "task": "evaluate filter"}  # the commands reading them


def cmd_systems(args) -> int:
    from madr.systems import known_names, make_system
    from madr.training.config import available_presets

    if args.name:
        from madr.catalog import system_card

        print(system_card(args.name, args.preset_dir or ()).to_markdown(uses=SYSTEM_CARD_USES))
        return 0
    rows = []
    for name in known_names():
        try:
            sy = make_system(name)
        except ValueError as exc:
            rows.append((name, "-", "-", "-", "-", f"cannot build: {exc}"))
            continue
        rows.append((name, str(sy.state_dim), str(sy.control_dim), str(sy.disturbance_dim), f"{sy.horizon:g}",
                     ",".join(available_presets(name, args.preset_dir or ())) or "-"))
    head = ("system", "state", "control", "disturbance", "horizon_s", "presets")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    for r in [head] + rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0


def _check_processes_agree(cfg, args) -> None:
    """Several processes train one run only with the same config, seed, process count and resume flag."""
    from madr import parallel

    with _flags(""):
        parallel.check_agreement(json_text({"config": cfg.to_dict(), "resume": args.resume,
                                            "processes": args.num_processes}, indent=None),
                                 "config (seed, learning rate, ...), --resume or --num-processes")


def cmd_train(args) -> int:
    from madr import parallel
    from madr.training import config as C
    from madr.training.run import settings_line, train

    with _flags("coordinator num_processes process_id"):
        parallel.initialize(args.coordinator, args.num_processes, args.process_id)
    main_process = parallel.is_main_process()  # the others train silently
    args.quiet = args.quiet or not main_process
    overrides = (C.parse_overrides(args.set or []) | _system_params(args.param)
                 | {k: v for k, v in (("train.seed", args.seed), ("objective", args.objective)) if v is not None})
    out = Path(args.out)
    with _flags("", resume_dir="--resume", config_file="--config", preset_dirs="--preset-dir"):
        cfg = C.run_config(args.system, args.method, preset=args.preset, preset_dirs=args.preset_dir or (),
                           config_file=args.config, resume_dir=out if args.resume else None, overrides=overrides,
                           steps=args.steps)
    _check_processes_agree(cfg, args)
    if not args.quiet:
        print(f"madr train {cfg.system} {settings_line(cfg)} -> {out}", file=sys.stderr)
    if args.tensorboard:
        _require_tensorboard()
    result = train(cfg, out, resume=args.resume, progress=not args.no_progress,
                   tensorboard=True if args.tensorboard else None)
    args.record = not result.finished  # nothing changed: commands.jsonl neither
    if main_process:
        print(result.to_markdown())
    return 0


def _require_tensorboard() -> None:
    from madr.training import config as C
    from madr.training.writers import require_tensorboard

    try:
        require_tensorboard()
    except ImportError as exc:
        raise C.ConfigError(f"--tensorboard: {exc}") from None


GRID_PARAMETERS = "objective times max_hours horizon"  # solve_to_file's, named as flags


def _system_params(items) -> dict:
    """``--param NAME=VALUE`` items as ``system_params.NAME`` overrides (the spelling ``madr grid`` takes)."""
    from madr.training import config as C

    params = C.parse_overrides(items or [])
    dotted = next((k for k in params if "." in k), None)
    if dotted is not None:
        raise C.ConfigError(f"--param: {dotted!r} is not a system parameter name (config fields go with --set)")
    return {f"system_params.{k}": v for k, v in params.items()}


def cmd_grid(args) -> int:
    from madr.grid import solve_to_file
    from madr.training.config import parse_overrides

    params = parse_overrides(args.param or [])
    _check_count("--times", args.times, 2)
    _check_seconds("--max-hours", args.max_hours, "hours")
    _check_seconds("--horizon", args.horizon)
    with _flags(GRID_PARAMETERS, points="--grid", params="--param", bounds="--bounds"):
        res = solve_to_file(args.system, args.out, points=args.grid, params=params, objective=args.objective,
                            times=args.times, horizon=args.horizon, accuracy=args.accuracy, max_hours=args.max_hours,
                            progress=not args.no_progress, bounds=_bounds(args.bounds or []),
                            log=lambda m: print(m, file=sys.stderr))
    print(res.to_markdown())
    return 0


def _grid_points(text: str):
    """``--grid``: one count (``101``) or one per state dimension (``41,41,81,81``)."""
    try:
        counts = [int(k) for k in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"points per state dimension: one integer or one per dimension separated "
                                         f"by commas (e.g. 41,41,81,81); got {text!r}") from None
    return counts[0] if len(counts) == 1 else tuple(counts)


def _bounds(items) -> dict:
    """``--bounds NAME=LO:HI`` (repeatable) -> ``{NAME: (LO, HI)}``; the library checks the ranges."""
    from madr.training.config import ConfigError

    out = {}
    for item in items:
        name, _, rng = item.partition("=")
        lo, sep, hi = rng.partition(":")
        try:
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            sep = ""
        if not name.strip() or not sep:
            raise ConfigError(f"--bounds: expected STATE=LO:HI (e.g. vx=-3:3), got {item!r}")
    return out


def _run_dir(run) -> Path:
    """The run directory of RUN (a directory, or a checkpoint file in one)."""
    return Path(run) if Path(run).is_dir() else Path(run).parent


def _load_run(args):
    """The run at ``args.run``, its system built from a name or from the ``--system`` the user typed
    (``load_value``: nothing the run records is imported)."""
    from madr.training import load_value

    return load_value(args.run, system=getattr(args, "system_spec", None))


def _load_grid(path, args):
    from madr.grid import GridSolution
    from madr.training import config as C

    try:
        return GridSolution.load(path, allow_unrecorded=getattr(args, "allow_unrecorded_grid", False),
                                 warn=lambda m: print(f"madr: warning: {m}", file=sys.stderr))
    except ValueError as exc:
        raise C.ConfigError(f"--grid: {exc}") from None


def _load_run_and_grid(args):
    grid = _load_grid(args.grid, args)
    return _load_run(args), grid


def cmd_evaluate_brt(args) -> int:
    from madr.evaluate.brt import brt_metrics
    from madr.training import config as C

    _check_finite("--tau", args.tau)
    for flag, v in (("--n-xy", args.n_xy), ("--n-psi", args.n_psi), ("--samples", args.samples)):
        _check_count(flag, v)
    trained, grid = _load_run_and_grid(args)
    try:
        m = brt_metrics(trained, grid, tau=args.tau, n_xy=args.n_xy, n_psi=args.n_psi, n_samples=args.samples)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    if args.json:
        print(json_text(m), end="")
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
    from madr.plots import check_game_figure, plot_games
    from madr.training import config as C

    g = _matchup_setup(args)
    try:
        check_game_figure(g.system)  # before the games are played
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    _, results = Mt.play_matchups(g.system, g.evaders, g.pursuers, g.x0, g.duration, args.dt,
                                  progress=not args.no_progress)
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    print(plot_games(results, g.system, path, n_show=args.n))
    return 0


def cmd_evaluate_safety(args) -> int:
    from madr.evaluate import safety as Sa

    _check_count("--n", args.n)
    _check_seconds("--dt", args.dt)
    _check_seed(args.seed)
    trained = _load_run(args)
    grid = _load_grid(args.grid, args) if args.grid else None
    with _flags("grid"):
        res = Sa.evaluate_run(trained, _run_dir(args.run), n=args.n, seed=args.seed, dt=args.dt,
                              disturbance=args.disturbance, grid=grid, warn=_warn)
    print(res.to_json() if args.json else res.to_markdown() + "\n", end="")
    return 0


def cmd_plot_training(args) -> int:
    from madr.plots import plot_training
    from madr.training import config as C

    run = Path(args.run)
    if not (run / "metrics.jsonl").is_file():
        raise C.ConfigError(f"{run} has no metrics.jsonl (a run directory from `madr train`)")
    out = Path(args.out) if args.out else run / "training.png"
    args.out = str(out)  # what this command writes (commands.jsonl)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        print(plot_training(run, out))
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    return 0


def cmd_plot_brt(args) -> int:
    from madr.plots import plot_brt

    from madr.training import config as C

    trained, grid = _load_run_and_grid(args)
    out = Path(args.out) if args.out else Path(args.run) / "plots"
    args.out = str(out)  # what this command writes (commands.jsonl)
    try:
        cert = None
        if args.certificate:
            from madr.export import certificate_for

            cert = certificate_for(trained, Path(args.certificate))
            if not all(isinstance(cert[k], (int, float)) for k in ("delta", "tau", "epsilon", "beta")):
                raise ValueError(f"certificate {args.certificate}: not a madr verify.json (delta, tau, epsilon and "
                                 f"beta must be numbers)")
        paths = plot_brt(trained, grid, out, certificate=cert)
    except ValueError as exc:
        raise C.ConfigError(str(exc)) from None
    for path in paths:
        print(path)
    return 0


MAX_COUNT = 10**9  # --n and the like: beyond this no evaluation fits this kind of machine's memory


def _check_count(flag: str, v, lo: int = 1):
    from madr.training import config as C

    if v is not None and v < lo:
        raise C.ConfigError(f"{flag} must be an integer >= {lo}, got {v}")
    if v is not None and v > MAX_COUNT:
        raise C.ConfigError(f"{flag} must be an integer <= {MAX_COUNT:,} (more does not fit in memory), got {v}")


def _check_seconds(flag: str, v, unit: str = "seconds"):
    """A finite positive number (None: the default applies)."""
    import math

    from madr.training import config as C

    if v is not None and not (math.isfinite(v) and v > 0):
        raise C.ConfigError(f"{flag} must be > 0 {unit} (a finite number), got {v}")


def _check_finite(flag: str, v):
    import math

    from madr.training import config as C

    if v is not None and not math.isfinite(v):
        raise C.ConfigError(f"{flag} must be a finite number, got {v}")


def _check_mpc_args(args):
    for flag, v in (("--mpc-samples", args.mpc_samples), ("--mpc-iterations", args.mpc_iterations),
                    ("--mpc-horizon", args.mpc_horizon)):
        _check_count(flag, v)
    _check_seconds("--mpc-dt", args.mpc_dt)


def _check_game_args(args):
    from madr.training import config as C

    _check_count("--n", args.n)
    _check_seconds("--dt", args.dt)
    if args.duration is not None and not (args.duration >= args.dt and args.duration < float("inf")):
        raise C.ConfigError(f"--duration must be at least one step (--dt {args.dt:g} s), got {args.duration}")
    _check_finite("--eps", args.eps)
    _check_seed(args.seed)


def _check_seed(seed):
    from madr.training import config as C

    if seed is not None and not 0 <= seed < 2**32:
        raise C.ConfigError(f"--seed must be an integer in [0, 2**32 - 1], got {seed}")


MATCHUP_PARAMETERS = "runs protocol initial_value"  # lineup's, named as flags


def _matchup_setup(args):
    """``madr matchup`` and ``madr plot game``: the ``madr.evaluate.lineup.Lineup`` the flags describe."""
    from madr.evaluate.lineup import lineup

    _check_game_args(args)
    grid = _load_grid(args.grid, args) if args.grid else None
    with _flags(MATCHUP_PARAMETERS, quoted="grid", protocol="--initial"):
        return lineup(args.system, args.evaders.split(","), args.pursuers.split(","), runs=args.runs or (),
                      grid=grid, protocol=args.initial, initial_value=getattr(args, "initial_value", None), n=args.n,
                      seed=args.seed, eps=args.eps, dt=args.dt, duration=args.duration,
                      log=lambda msg: print(msg, file=sys.stderr))


def cmd_matchup(args) -> int:
    from madr.evaluate import matchup as Mt
    from madr.plots import plot_games, plot_heatmap

    g = _matchup_setup(args)
    table, results = Mt.play_matchups(g.system, g.evaders, g.pursuers, g.x0, g.duration, args.dt,
                                      progress=not args.no_progress)
    out = Path(args.out)
    Mt.write_tables(table, out)
    Mt.write_starts(g.x0, g.which, out)
    _figure(plot_heatmap, table, out / "capture_rate.png",
            f"{g.system.name}: capture rate (%), n = {args.n}, {g.duration:g} s")
    _figure(plot_games, results, g.system, out / "games.png")
    if args.json:
        print(json_text({k: table[k] for k in ("capture_rate", "time_to_capture", "nonfinite")}), end="")
    else:
        print(f"capture rate (%), {g.which}, {g.duration:g} s, dt {args.dt}")
        print(Mt.table_markdown(table, "capture_rate", ".0f"))
        print("\nmean time to capture (s), over captured runs")
        print(Mt.table_markdown(table, "time_to_capture", ".2f"))
        print(f"\ntables, heatmap and trajectories in {out}")
    return 0


VERIFY_PARAMETERS = "epsilon beta n attempts policy seed grid tau adversary"  # verify_run's, named as flags


def cmd_verify(args) -> int:
    from madr.evaluate import certificate as Ce
    from madr.training import config as C

    with _flags(VERIFY_PARAMETERS):
        Ce.check_settings(args.epsilon, args.beta, args.n, args.attempts, args.policy)
    _check_seconds("--dt", args.dt)
    for flag in ("--n", "--calibration", "--chunk", "--truth-samples"):
        _check_count(flag, getattr(args, flag[2:].replace("-", "_")))
    _check_seed(args.seed)
    _check_mpc_args(args)
    trained = _load_run(args)
    require_learned_value(trained, "madr verify needs a learned value", args.run, C.ConfigError)
    grid = _load_grid(args.grid, args) if args.grid else None  # checked before any rollout
    out = Path(args.out) if args.out else _run_dir(args.run) / "verify"
    args.out = str(out)  # what this command writes (commands.jsonl)
    with _flags(VERIFY_PARAMETERS, taus="--times"):
        cert = Ce.verify_run(trained, out, run=str(args.run), epsilon=args.epsilon, beta=args.beta, n=args.n,
                             calibration=args.calibration, adversary=args.adversary, policy=args.policy,
                             tau=args.tau, dt=args.dt, attempts=args.attempts, chunk=args.chunk, seed=args.seed,
                             grid=grid, truth_samples=args.truth_samples, mpc_samples=args.mpc_samples,
                             mpc_iterations=args.mpc_iterations, mpc_horizon=args.mpc_horizon, mpc_dt=args.mpc_dt,
                             progress=not args.no_progress, warn=_warn)
    print(cert.to_json() if args.json else cert.to_markdown() + "\n", end="")
    return 0 if cert.certified else 1


def _check_refine_args(args):
    """The counts' memory bound and the CLI's units, before ``Refinement.check`` (which names parameters)."""
    for flag in ("rounds", "steps_per_round", "patience", "calibration", "pool", "n", "attempts", "chunk",
                 "truth_samples"):
        _check_count("--" + flag.replace("_", "-"), getattr(args, flag))
    _check_seconds("--dt", args.dt)
    _check_seconds("--lr", args.lr, "(a rate)")
    _check_mpc_args(args)


def cmd_refine(args) -> int:
    from dataclasses import fields

    from madr import refine as Rf

    _check_refine_args(args)
    names = [f.name for f in fields(Rf.Refinement)]
    st = Rf.Refinement(**{k: getattr(args, k) for k in names if hasattr(args, k)})
    with _flags(" ".join(names)):
        st.check()
    run = Path(args.run)
    out = Path(args.out) if args.out else run.parent / f"{(run if run.is_dir() else run.parent).name}-refined"
    args.out = str(out)  # what this command writes (commands.jsonl)
    grid = _load_grid(args.grid, args) if args.grid else None
    with _flags("grid adversary"):
        res = Rf.refine(run, out, st, resume=args.resume, progress=not args.no_progress,
                        system=getattr(args, "system_spec", None), grid=grid, truth_samples=args.truth_samples,
                        log=None if args.json else (lambda line: print(line, file=sys.stderr)), warn=_warn)
    if args.json:
        print(res.to_json(), end="")
        return 0
    print(res.to_markdown())
    print(f"certify with fresh samples: madr verify {out} --policy {st.policy} --adversary {st.adversary} "
          f"--epsilon {st.epsilon:g} --beta {st.beta:g} (seed {res.record['certificate_seed']}, used by no round)")
    return 0


EXPLOITABILITY_PARAMETERS = "side starts tau"  # evaluate_run's, named as flags


def cmd_evaluate_exploitability(args) -> int:
    from madr.evaluate import exploitability as Ex

    _check_count("--n", args.n)
    _check_seconds("--dt", args.dt)
    _check_seed(args.seed)
    _check_count("--mpc-samples", args.mpc_samples)
    _check_count("--mpc-iterations", args.mpc_iterations)
    with _flags(EXPLOITABILITY_PARAMETERS):
        Ex.check_settings(args.side)
    trained = _load_run(args)
    out = Path(args.out) if args.out else _run_dir(args.run) / "exploitability"
    args.out = str(out)  # what this command writes (commands.jsonl)
    with _flags(EXPLOITABILITY_PARAMETERS):
        res = Ex.evaluate_run(trained, out, side=args.side, n=args.n, starts=args.starts, band=args.band,
                              tau=args.tau, dt=args.dt, mpc_samples=args.mpc_samples,
                              mpc_iterations=args.mpc_iterations, tolerance=args.tolerance, seed=args.seed)
    print(res.to_json() if args.json else res.to_markdown() + "\n", end="")
    return 0


def _lookahead(text: str) -> float | None:
    """``--lookahead``: 'dt' (None: the game's step) or seconds >= 0."""
    from madr.training import config as C

    try:
        seconds = None if text == "dt" else float(text)
    except ValueError:
        seconds = float("nan")
    if seconds is not None and not 0 <= seconds < float("inf"):
        raise C.ConfigError(f"--lookahead must be 'dt' or seconds >= 0, got {text}")
    return seconds


FILTER_PARAMETERS = "lookahead trust fallback"  # evaluate_run's, named as flags


def cmd_evaluate_filter(args) -> int:
    from madr.evaluate import filtering as Fe
    from madr.training import config as C

    _check_count("--n", args.n)
    for flag, unit in (("--rate", "(1/s)"), ("--dt", "seconds"), ("--duration", "seconds")):
        _check_seconds(flag, getattr(args, flag[2:]), unit)
    _check_finite("--threshold", args.threshold)
    _check_seed(args.seed)
    _check_mpc_args(args)
    lookahead = _lookahead(args.lookahead)
    with _flags(FILTER_PARAMETERS):
        Fe.check_settings(lookahead, args.trust, args.fallback)
    trained = _load_run(args)
    require_learned_value(trained, "a safety filter needs a learned value", args.run, C.ConfigError)
    out = Path(args.out) if args.out else Path(args.run) / "filter"
    args.out = str(out)  # what this command writes (commands.jsonl)
    with _flags(FILTER_PARAMETERS):
        res = Fe.evaluate_run(trained, out, adversaries=args.adversary.split(","), n=args.n, seed=args.seed,
                              threshold=args.threshold, rate=args.rate, duration=args.duration, dt=args.dt,
                              lookahead=lookahead, trust=args.trust, fallback=args.fallback,
                              mpc_samples=args.mpc_samples, mpc_iterations=args.mpc_iterations,
                              mpc_horizon=args.mpc_horizon, mpc_dt=args.mpc_dt, progress=not args.no_progress,
                              warn=_warn)
    print(res.to_json() if args.json else res.to_markdown() + "\n", end="")
    return 0


def cmd_export(args) -> int:
    from madr.export import ExportError, export_run
    from madr.training import config as C

    try:
        trained = _load_run(args)
        res = export_run(trained, Path(args.out), run_dir=Path(args.run) if Path(args.run).is_dir() else None,
                         formats=_names(args.format), threshold=args.threshold, lookahead=args.lookahead,
                         trust=args.trust, platforms=_names(args.platforms),
                         certificate=Path(args.certificate) if args.certificate else None,
                         progress=None if args.json else lambda m: print(m, file=sys.stderr))
    except ExportError as exc:
        raise C.ConfigError(_flag_names(str(exc), "trust format threshold lookahead platforms out certificate")) from None
    if args.json:
        print(res.to_json(), end="")
        return 0
    cert = res.manifest["certificate"]
    print(res.to_markdown())
    print(f"{res.out}: {len(res.manifest['files'])} files; certificate: "
          + (f"delta {cert['delta']:.4g} at epsilon {cert['epsilon']:g}, beta {cert['beta']:g}" if cert else "none"))
    return 0


def _names(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def cmd_report(args) -> int:
    from madr.report import write_report
    from madr.training import config as C

    run = Path(args.run)
    if not run.is_dir():
        raise C.ConfigError(f"madr report takes a run directory, got {run}")
    out = Path(args.out) if args.out else run / "report.html"
    args.out = str(out)  # what this command writes (commands.jsonl)
    if out.exists() and not args.force:
        raise C.ConfigError(f"--out {out} exists: pass --force to replace it, or choose another --out")
    trained = _load_run(args)
    grid = _load_grid(args.grid, args) if args.grid else None
    with _flags("grid"):
        print(write_report(run, out, trained, grid, warn=_warn))
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with madr's error shape: one ``madr: error:`` line naming the command, exit code 2."""

    def error(self, message):
        command = self.prog.removeprefix("madr").strip()
        sys.stderr.write(f"madr: error: {command + ': ' if command else ''}{message} (see {self.prog} --help)\n")
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    from madr.training.method import METHODS

    p = _Parser(prog="madr", description="MPC-guided adversarial DeepReach (HJI reachability).")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("systems", help="list systems with dimensions, horizons and presets; one system's "
                       "parameters, presets and hooks")
    s.add_argument("name", nargs="?", help="one system: its parameters with defaults, presets and hooks")
    s.add_argument("--preset-dir", action="append", metavar="DIR", help="also list presets in DIR")
    s.set_defaults(func=cmd_systems)

    t = sub.add_parser("train", help="train a value function")
    t.add_argument("system", help="a system name or an import path package.module:factory")
    t.add_argument("--method", choices=tuple(METHODS), help="default: the method of the --config file, the preset, or the "
                   "resumed run (the shipped presets: vanilla)")
    t.add_argument("--preset", default="quick", help="a preset name (default quick; `madr systems SYSTEM` lists a "
                   "system's presets)")
    t.add_argument("--preset-dir", action="append", metavar="DIR",
                   help="search DIR/<system>/<preset>.yaml and DIR/<preset>.yaml first (also $MADR_PRESET_PATH)")
    t.add_argument("--config", help="a YAML config file instead of a preset")
    t.add_argument("--out", required=True, help="run directory (config.yaml, metrics.jsonl, checkpoint_*.npz)")
    t.add_argument("--steps", type=int, help="total steps (isaacs: rounds); the curriculum keeps its share of the run")
    t.add_argument("--seed", type=int, help="the training seed (train.seed; default: the config's)")
    t.add_argument("--objective", choices=OBJECTIVE_NAMES, help="the game's objective (default: the config's)")
    t.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override a config field, e.g. train.lr=1e-4")
    t.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="system parameter, e.g. speed=0.6 (as in madr grid; the same as --set system_params.NAME=V)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    t.add_argument("--tensorboard", action="store_true", help="also write TensorBoard scalars to OUT/tensorboard "
                   "(pip install 'madr[tensorboard]'); a resumed run that has them goes on writing them")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--quiet", action="store_true", help="no settings line on stderr")
    t.add_argument("--coordinator", metavar="HOST:PORT", help="jax.distributed coordinator (process 0's address); "
                   "with --num-processes and --process-id. Default: detect Slurm/Open MPI, else one process")
    t.add_argument("--num-processes", type=int, help="processes in a multi-process run (with --coordinator)")
    t.add_argument("--process-id", type=int, help="this process's index, 0 to --num-processes - 1")
    t.set_defaults(func=cmd_train)

    g = sub.add_parser("grid", help="ground truth by grid dynamic programming (hj_reachability)")
    g.add_argument("system", help="a system name or an import path package.module:factory")
    g.add_argument("--grid", type=_grid_points, default=101,
                   help="points per state dimension: one count, or one per dimension (e.g. 41,41,81,81)")
    g.add_argument("--out", required=True, help="output .npz (axes, taus, values, settings)")
    g.add_argument("--objective", default="avoid", choices=OBJECTIVE_NAMES, help="the game's objective (default avoid)")
    g.add_argument("--times", type=int, default=11, help="stored times-to-go, evenly spaced from 0 to the horizon")
    g.add_argument("--horizon", type=float, help="seconds (default: the system's)")
    g.add_argument("--accuracy", default="very_high", choices=("low", "medium", "high", "very_high"),
                   help="hj_reachability's spatial and time-integration order (default very_high)")
    g.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="system parameter (e.g. speed=0.6) or reduction option (e.g. extent=2.5 for dubins6d)")
    g.add_argument("--bounds", action="append", metavar="STATE=LO:HI",
                   help="the grid's range on a state dimension, containing the sampling box's (default: the box); "
                        "e.g. vx=-3:3 where play from the box leaves it")
    g.add_argument("--max-hours", type=float, default=2.0, help="refuse grids estimated to take longer (default 2)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.set_defaults(func=cmd_grid)

    e = sub.add_parser("evaluate", help="evaluate a trained run")
    esub = e.add_subparsers(dest="what", required=True)
    eb = esub.add_parser("brt", help="unsafe volumes and IOU against a grid solution")
    eb.add_argument("run", help="run directory or checkpoint file")
    _grid_arguments(eb, required=True)
    _system_argument(eb)
    eb.add_argument("--tau", type=float, help="time-to-go in seconds (default: the grid's last)")
    eb.add_argument("--n-xy", type=int, default=121, help="Dubins slice: points per relative position axis")
    eb.add_argument("--n-psi", type=int, default=72, help="Dubins slice: relative headings")
    eb.add_argument("--samples", type=int, default=200_000, help="other systems: uniform samples of the box")
    eb.add_argument("--json", action="store_true", help="print the result as JSON")
    eb.set_defaults(func=cmd_evaluate_brt)
    es = esub.add_parser("safety", help="safe rate and cost error of rollouts from states the value calls safe")
    es.set_defaults(func=cmd_evaluate_safety)
    es.add_argument("run", help="run directory or checkpoint file")
    es.add_argument("--n", type=int, default=100_000, help="rollouts, from uniform states with V(x, T) > 0 "
                    "(default 100,000)")
    es.add_argument("--seed", type=int, default=0, help="seed of the start states (default 0)")
    es.add_argument("--dt", type=float, default=0.005, help="rollout step, seconds (default 0.005)")
    es.add_argument("--disturbance", default="value", choices=("value", "mpc"),
                    help="player II: the value's d* (default) or sampling-based MPC")
    _grid_arguments(es, help="a grid of the same game (storing tau = T): start only from states both the value "
                    "and the grid call safe (winnable)")
    es.add_argument("--json", action="store_true", help="print the result as JSON")
    _system_argument(es)

    ee = esub.add_parser("exploitability", help="how much a searched best response beats what a run's own players "
                         "predict (MPC over the whole game against the frozen player)")
    ee.add_argument("run", help="run directory or checkpoint file")
    ee.add_argument("--side", default="both", help="control (freeze player I, search d), disturbance, or both")
    ee.add_argument("--n", type=int, default=100, help="start states")
    ee.add_argument("--starts", default="uniform", help="uniform (the sampling box) or band (|V(x, tau)| <= --band)")
    ee.add_argument("--band", type=float, default=0.5, help="--starts band: |V| <= this (default 0.5)")
    ee.add_argument("--tau", type=float, help="game length, seconds (default: the horizon)")
    ee.add_argument("--dt", type=float, default=0.05, help="input hold and step, seconds (tau must be a multiple)")
    ee.add_argument("--mpc-samples", type=int, default=100, help="sampled sequences per iteration")
    ee.add_argument("--mpc-iterations", type=int, default=10, help="search iterations (default 10)")
    ee.add_argument("--tolerance", type=float, help="a start is beaten when its gap exceeds this (default: dt)")
    ee.add_argument("--seed", type=int, default=0, help="seed of the starts and the search (default 0)")
    ee.add_argument("--out", help="folder for exploitability.json (default: RUN/exploitability)")
    _system_argument(ee)
    ee.add_argument("--json", action="store_true", help="print the result as JSON")
    ee.set_defaults(func=cmd_evaluate_exploitability)

    ef = esub.add_parser("filter", help="a nominal task controller with and without safety filters vs adversaries")
    ef.add_argument("run", help="run directory or checkpoint file (a learned value)")
    ef.add_argument("--adversary", default="value,mpc",
                    help="comma list of value, mpc, zero or run directories (their player II)")
    ef.add_argument("--n", type=int, default=100, help="start states")
    ef.add_argument("--seed", type=int, default=0, help="seed of the start states and the MPC searches (default 0)")
    ef.add_argument("--threshold", type=float, default=0.0, help="filters act where V <= threshold")
    ef.add_argument("--rate", type=float, default=1.0, help="minimal-change filter: dV/dt >= -rate (V - threshold)")
    ef.add_argument("--lookahead", default="0", help="least-restrictive filter: also require V > threshold after "
                    "holding the nominal input this long against d* (seconds, or 'dt' for the game's step; default 0)")
    ef.add_argument("--trust", default="everywhere",
                    help="where the filters believe the value: everywhere (default), or only inside the sampling "
                    "box it was trained on (outside it they play the value's u*)")
    ef.add_argument("--duration", type=float, help="seconds (default: the task's)")
    ef.add_argument("--dt", type=float, help="seconds (default: the task's)")
    ef.add_argument("--fallback", default="gradient", help="player I where the least-restrictive filter "
                    "intervenes, and the unfiltered value controller: gradient (u*, default), lookahead or online-mpc")
    _mpc_arguments(ef)
    ef.add_argument("--out", help="folder (default: RUN/filter)")
    ef.add_argument("--json", action="store_true", help="print the result as JSON")
    ef.add_argument("--no-progress", action="store_true", help="no progress bar")
    _system_argument(ef)
    ef.set_defaults(func=cmd_evaluate_filter)

    vf = sub.add_parser("verify", help="certified safe set by scenario optimisation against an adversary")
    vf.add_argument("run", help="run directory or checkpoint file (a learned value)")
    vf.add_argument("--epsilon", type=float, default=1e-3, help="violation probability to certify, in (0, 1)")
    vf.add_argument("--beta", type=float, default=1e-10, help="confidence 1 - beta, beta in (0, 1)")
    vf.add_argument("--n", type=int, default=100_000, help="certifying samples N")
    vf.add_argument("--calibration", type=int, help="calibration samples that choose delta (default: N)")
    vf.add_argument("--adversary", default="value", help="value | mpc | RUN_DIR (another run's player II)")
    vf.add_argument("--policy", default="gradient", help="player I: gradient (the value's u*, default), "
                    "lookahead (one-step minimax on the value, 0.2 s hold; Box inputs) or online-mpc "
                    "(receding-horizon sampling-based MPC over the value, the --mpc-* budget)")
    vf.add_argument("--tau", type=float, help="time-to-go and rollout length, seconds (default: the horizon)")
    vf.add_argument("--dt", type=float, default=0.05, help="rollout step, seconds")
    vf.add_argument("--attempts", type=int, default=3, help="certification attempts (beta is split over them)")
    vf.add_argument("--chunk", type=int, help="rollouts per compiled call (default 10000; mpc 1000)")
    _grid_arguments(vf, help="a `madr grid` .npz: also report false-safe fractions against it, and recovery over "
                    "the whole box where the grid is exact there (madr.evaluate.truth)")
    vf.add_argument("--truth-samples", type=int, default=1_000_000,
                    help="uniform box samples for the whole-box comparison with --grid (default 1,000,000)")
    _system_argument(vf)
    _mpc_arguments(vf)
    vf.add_argument("--seed", type=int, help="the certifying draw's seed (default 0; a refined run: the smallest "
                    "seed its refinement did not use; a used one is refused)")
    vf.add_argument("--out", help="folder for verify.json and certified_volume.png (default: RUN/verify)")
    vf.add_argument("--json", action="store_true", help="print the result as JSON")
    vf.add_argument("--no-progress", action="store_true", help="no progress bar")
    vf.set_defaults(func=cmd_verify)

    ex = sub.add_parser("export", help="the value, its gradient, u*, d* and the safety filter as jax.export and "
                        "ONNX artefacts with a manifest (madr.deploy.load reads them)")
    ex.add_argument("run", help="run directory or checkpoint file (a finished vanilla, mpc or madr run)")
    ex.add_argument("--out", required=True, help="new (or empty) directory for the artefacts and manifest.json")
    ex.add_argument("--format", default="jax,onnx", help="jax, onnx or both (default jax,onnx)")
    ex.add_argument("--threshold", type=float, default=0.0, help="the filter acts where V <= threshold")
    ex.add_argument("--lookahead", type=float, default=0.0, help="the filter also requires V > threshold after "
                    "holding the nominal input this many seconds against d* (default 0)")
    ex.add_argument("--trust", default="box", help="box (default: outside the sampling box the filter plays u*) "
                    "or everywhere")
    ex.add_argument("--certificate", help="a verify.json of this checkpoint to include (default: RUN/verify/verify.json "
                    "if it certifies this checkpoint)")
    ex.add_argument("--platforms", default="cpu", help="jax.export lowering platforms, e.g. cpu,cuda (default cpu)")
    _system_argument(ex)
    ex.add_argument("--json", action="store_true", help="print the manifest as JSON")
    ex.set_defaults(func=cmd_export)

    rp = sub.add_parser("report", help="one self-contained HTML page about a run: config, curves, BRT against a "
                        "grid, certificates, refinement, filters, safety, matchups, exports, and the commands")
    rp.add_argument("run", help="run directory")
    _grid_arguments(rp, help="a `madr grid` .npz: add the BRT panels and metrics against it")
    rp.add_argument("--out", help="the HTML file (default: RUN/report.html)")
    rp.add_argument("--force", action="store_true", help="replace an existing --out")
    _system_argument(rp)
    rp.set_defaults(func=cmd_report)

    rf = sub.add_parser("refine", help="counterexample-guided refinement of a value against a certificate's "
                        "closed loop")
    rf.add_argument("run", help="run directory or checkpoint file (vanilla, mpc or madr)")
    rf.add_argument("--rounds", type=int, default=6, help="rounds of calibration + training (default 6)")
    rf.add_argument("--steps-per-round", type=int, default=500, help="training steps per round (default 500)")
    rf.add_argument("--target-share", type=float, help="stop when the estimated certified share of the box "
                    "reaches this, in (0, 1]")
    rf.add_argument("--patience", type=int, default=2, help="stop after this many rounds without growth")
    rf.add_argument("--min-gain", type=float, default=0.002,
                    help="growth of the certified share (a share of the box) that counts; closer rounds tie (default 0.002)")
    rf.add_argument("--policy", default="gradient", help="player I of the closed loop: gradient, lookahead or "
                    "online-mpc (as in verify)")
    rf.add_argument("--adversary", default="value", help="value | mpc | RUN_DIR (as in verify)")
    rf.add_argument("--epsilon", type=float, default=1e-3, help="the certificate's epsilon (chooses delta)")
    rf.add_argument("--beta", type=float, default=1e-10, help="the certificate's beta")
    rf.add_argument("--n", type=int, default=100_000, help="the certificate's N (chooses delta)")
    rf.add_argument("--attempts", type=int, default=3, help="the certificate's attempts")
    rf.add_argument("--calibration", type=int, default=20_000, help="calibration rollouts per round")
    rf.add_argument("--search", type=int, default=0, help="more rollouts per round from the band 0 <= V <= "
                    "--search-band, for counterexamples only (never delta); default 0")
    rf.add_argument("--search-band", type=float, default=0.1, help="upper end of the search band (default 0.1)")
    rf.add_argument("--dt", type=float, default=0.05, help="rollout step, seconds")
    rf.add_argument("--pool", type=int, default=20_000, help="counterexample states kept for training")
    rf.add_argument("--pool-share", type=float, default=0.5, help="share of each PDE batch taken from the pool")
    rf.add_argument("--labels", default="method", help="method (default: the method's own MPC labels for mpc / "
                    "madr, none for vanilla) or outcome (also: V at pool states no higher than the failing "
                    "rollout's own outcome, its payoff over the rest of the game (avoid: min of l); a hinge)")
    rf.add_argument("--no-mpc-labels", dest="mpc_labels", action="store_false", help="make no MPC labels for an "
                    "mpc / madr run: refine its value as a vanilla value is refined (PDE loss on the batch with "
                    "pool states, and the outcome hinge with --labels outcome)")
    rf.add_argument("--outcome-weight", type=float, default=1.0, help="weight of the outcome hinge")
    rf.add_argument("--lr", type=float, help="learning rate (default: the training's final rate)")
    rf.add_argument("--chunk", type=int, default=10_000, help="rollouts per compiled call")
    _mpc_arguments(rf)
    _system_argument(rf)
    _grid_arguments(rf, help="a `madr grid` .npz of the same game: each round also logs recovery and false-safe "
                    "against it (logging only)")
    rf.add_argument("--truth-samples", type=int, default=200_000, help="box samples per round for --grid")
    rf.add_argument("--out", help="the refined run's directory (default: RUN-refined next to RUN)")
    rf.add_argument("--resume", action="store_true", help="continue the refinement in --out")
    rf.add_argument("--json", action="store_true", help="print the result as JSON")
    rf.add_argument("--no-progress", action="store_true", help="no progress bar")
    rf.set_defaults(func=cmd_refine)

    mt = sub.add_parser("matchup", help="capture-rate and time-to-capture tables for evader/pursuer pairings")
    _matchup_arguments(mt)
    mt.add_argument("--out", default="runs/matchup", help="folder for the tables, the heatmap and the games "
                    "(default runs/matchup)")
    mt.add_argument("--json", action="store_true", help="print the tables as JSON")
    mt.set_defaults(func=cmd_matchup)

    pl = sub.add_parser("plot", help="figures")
    psub = pl.add_subparsers(dest="what", required=True)
    pg = psub.add_parser("game", help="both players' paths for a few initial states, one panel per pairing")
    _matchup_arguments(pg, n_default=3)
    pg.add_argument("--out", default="runs/games.png", help="PNG path")
    pg.set_defaults(func=cmd_plot_game)
    pt = psub.add_parser("training", help="training curves of a run (losses, curriculum; ISAACS: leaderboard)")
    pt.add_argument("run", help="run directory")
    pt.add_argument("--out", help="PNG path (default: RUN/training.png)")
    pt.set_defaults(func=cmd_plot_training)
    pb = psub.add_parser("brt", help="zero-level sets, learned against grid, on 2D slices")
    pb.add_argument("run", help="run directory or checkpoint file")
    _grid_arguments(pb, required=True)
    _system_argument(pb)
    pb.add_argument("--out", help="folder for the PNGs (default: RUN/plots)")
    pb.add_argument("--certificate", help="a verify.json of this checkpoint: also draw its certified level V = delta "
                    "at its time-to-go (a JSON file, read as data)")
    pb.set_defaults(func=cmd_plot_brt)
    return p


def _matchup_arguments(mt, n_default: int = 100):
    mt.add_argument("system", help="a system name or an import path package.module:factory")
    from madr.evaluate.players import PLAYERS

    mt.add_argument("--evaders", default="dp,madr,vanilla", help=f"comma list of {', '.join(PLAYERS)}")
    mt.add_argument("--pursuers", default="dp,madr-follow,madr,vanilla", help="comma list, as --evaders")
    _grid_arguments(mt, help="a `madr grid` .npz (dp players and initial states)")
    mt.add_argument("--runs", nargs="*", help="run directories; players are found by their method and objective")
    mt.add_argument("--n", type=int, default=n_default, help=f"initial states (default {n_default})")
    mt.add_argument("--seed", type=int, default=0, help="seed of the initial states (default 0)")
    mt.add_argument("--duration", type=float, help="seconds (default: the system's horizon; longer games keep the "
                    "stationary full-horizon policies)")
    mt.add_argument("--initial",
                    help="a protocol the system declares (its first is the default). Dubins: near (0 < V_DP < 0.1, "
                         "default), far (cars >= 3 m apart), random; games with an arena: random (uniform, both in "
                         "the arena, not captured)")
    mt.add_argument("--initial-value", metavar="RUN",
                    help="a run whose learned V(x, T) picks the start states of a protocol that needs a value where "
                         "no grid exists (drone20d near: 0 < V < 0.1, the pursuer's downwash nearer than the walls)")
    mt.add_argument("--dt", type=float, default=0.05, help="step and input hold, seconds (default 0.05)")
    mt.add_argument("--eps", type=float, default=0.02, help="MADR-FOLLOW switch threshold")
    mt.add_argument("--no-progress", action="store_true", help="no progress bar")


def _system_argument(p):
    p.add_argument("--system", dest="system_spec", metavar="SPEC",
                   help="the run's system, when it records an import path (package.module:factory): madr imports "
                        "code only when you name it here, never because a file names it")


def _grid_arguments(p, required: bool = False, help: str = "a `madr grid` .npz"):
    p.add_argument("--grid", required=required, help=help)
    p.add_argument("--allow-unrecorded-grid", action="store_true",
                   help="accept a grid file that records no game fingerprint (older madr): only its system name "
                        "can be checked")


def _mpc_arguments(p):
    p.add_argument("--mpc-samples", type=int, default=50, help="mpc adversary or online-mpc controller: samples N per iteration")
    p.add_argument("--mpc-iterations", type=int, default=5, help="mpc adversary: iterations K")
    p.add_argument("--mpc-horizon", type=int, default=10, help="mpc adversary: horizon steps H")
    p.add_argument("--mpc-dt", type=float, help="mpc adversary: planning step, seconds (default: the run's mpc.dt)")


def _on_signal(signum, frame):
    """SIGINT / SIGTERM in the ``madr`` command: one line, then leave at once. Nothing is unwound: an exception
    raised here could land inside an import of a C extension (and become an ImportError) or in XLA's threads'
    teardown (which segfaulted); the temporary files of writes in progress are removed (no final name is ever
    half-written), a checkpoint is complete or absent, and the run lock dies with the process."""
    import signal

    from madr.files import remove_pending_temporaries

    if not _LEAVING.acquire(blocking=False):  # the watcher and the main thread both saw it: one of them speaks
        threading.Event().wait()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        remove_pending_temporaries()
        what = "terminated" if signum == signal.SIGTERM else "interrupted"
        train = len(sys.argv) > 1 and sys.argv[1] == "train"
        tail = "the newest checkpoint is intact; continue with --resume" if train else "nothing was left half-written"
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        os.write(2, f"madr: error: {what}; {tail}\n".encode())
    finally:  # whatever failed above (a stderr no one reads: EPIPE), leave: the other thread waits on _LEAVING
        os._exit(143 if signum == signal.SIGTERM else 130)


_LEAVING = threading.Lock()  # taken by the first thread to act on a signal


def install_signal_handlers() -> None:
    """SIGINT / SIGTERM end the process through ``_on_signal``, also while the main thread is inside a long
    compiled call: Python runs a handler only between bytecodes of the main thread, so the C-level handler's
    wakeup byte (``signal.set_wakeup_fd``) is also read by a daemon thread, which acts at once (XLA releases
    the interpreter while it compiles and computes). Main thread only."""
    import signal
    import threading

    r, w = os.pipe()
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)

    def watch():
        while True:
            for signum in os.read(r, 16):
                if signum in (signal.SIGINT, signal.SIGTERM):
                    _on_signal(signum, None)

    threading.Thread(target=watch, name="madr-signals", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    if argv is None and threading.current_thread() is threading.main_thread():
        # the command itself (not a call from Python): first, since building the parser imports JAX (seconds)
        install_signal_handlers()
    try:
        args = build_parser().parse_args(argv)
        code = _dispatch(args)
        _record(args, sys.argv[1:] if argv is None else list(argv), code)
        return code
    except KeyboardInterrupt:  # called from Python (tests, notebooks): one line, the process is its owner's
        print("madr: error: interrupted", file=sys.stderr)
        return 130


def _record(args, argv: list[str], code: int) -> None:
    """Append the command to the ``commands.jsonl`` of the run directory it wrote into (train and refine: their
    run; the others: when their output lies inside the run they read), when it ran (exit 0, or 1: a result
    that says no). A command whose output went elsewhere leaves the run it read untouched."""
    from madr.training.run import is_run_dir

    parallel = sys.modules.get("madr.parallel")
    if code not in (0, 1) or not getattr(args, "record", True) or (
            parallel is not None and not parallel.is_main_process()):
        return
    out = getattr(args, "out", None)
    if args.command in ("train", "refine"):
        run = out
    elif args.command == "evaluate" and getattr(args, "what", None) == "safety":
        run = args.run  # safety.json and cost_error.png go beside the checkpoints
    else:
        run = getattr(args, "run", None)
        if not run or not out or not Path(out).resolve().is_relative_to(Path(run).resolve()):
            return
    if not run or not Path(run).is_dir() or not is_run_dir(Path(run)):
        return
    try:
        from madr.report import record_command

        record_command(Path(run), argv, code)
    except OSError:
        pass


def _dispatch(args) -> int:
    """Run the command; a user's error is one ``madr: error:`` line and its exit code."""
    from madr.systems.registry import SystemSpecError, is_import_path
    from madr.training import OutOfMemory, RunDirError, TrainingDiverged
    from madr.training.config import ConfigError

    typed = [getattr(args, k, None) for k in ("system", "system_spec", "name")]  # name: `madr systems NAME`
    if any(isinstance(v, str) and is_import_path(v) for v in typed) and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # an import path the user typed: found after installed modules
    try:
        return args.func(args)
    except SystemSpecError as exc:
        print(f"madr: error: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"madr: error: {str(exc).removeprefix('config error: ')}", file=sys.stderr)
        return 2
    except RunDirError as exc:  # the request does not fit the run directory
        print(f"madr: error: {_flag_names(str(exc), 'out resume')}", file=sys.stderr)
        return 2
    except (TrainingDiverged, OutOfMemory) as exc:  # the run itself failed
        print(f"madr: error: {_flag_names(str(exc), 'lr')}", file=sys.stderr)
        return 1
    except MemoryError:
        print("madr: error: out of memory; ask for fewer states or samples (--n, --samples, --grid)",
              file=sys.stderr)
        return 1
    except OSError as exc:  # a path the user named cannot be read or written
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"madr: error: cannot use{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2


def entry() -> None:
    """The ``madr`` console script: ``main()``, then leave without interpreter teardown (XLA's threads and a
    signal arriving during teardown are what crashed or killed finished commands); a multi-process job is
    shut down first, and output is flushed."""
    code = main()
    parallel = sys.modules.get("madr.parallel")
    if parallel is not None and parallel.joined():
        try:
            import jax

            jax.distributed.shutdown()
        except Exception:  # noqa: BLE001 (best effort: the work is done and written)
            pass
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    entry()
