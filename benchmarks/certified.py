"""Certified safe sets against whole-box truth: train, certify, compare with the grid; one record per run.

    .venv/bin/python benchmarks/certified.py run --system dubins6d_nowalls --method vanilla --seeds 0 1 2
    .venv/bin/python benchmarks/certified.py table          # benchmarks/results/certified.md from the records

``run`` trains each seed on the ``--preset`` (default quick) into ``runs/certified/<system>-<method>-s<seed>``
(kept, resumed if present), solves the grid once (``runs/grid_<system>_101.npz``), runs
``madr verify RUN --grid GRID --epsilon E --beta B --json`` (gradient controller, value adversary unless
``--adversary``) and appends a record to ``benchmarks/results/certified.json`` with the keys ``system, method,
refined, seed, controller, adversary, epsilon, beta, delta, k, n, certified_share, uncorrected_share,
true_safe_share, recovery, boundary_recovery, certified_false_safe, wall_s`` (``null`` where no exact truth
exists; ``wall_s`` = training + certificate) plus the machine and the commands. ``certified_share`` and
``uncorrected_share`` are the certificate's own (uniform over the whole box); the truth columns are over the
states whose reduced state lies inside the grid (``truth_region_share`` of the box; outside, the grid clamps). ``table`` prints mean and
standard deviation over seeds per (system, method, refined, controller, adversary, epsilon, beta).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness import MADR, REPO, mean_std, provenance, sh, store  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "certified.json"
KEYS = ("system", "method", "refined", "seed", "controller", "adversary", "epsilon", "beta", "delta", "k", "n",
        "certified_share", "uncorrected_share", "true_safe_share", "recovery", "boundary_recovery",
        "certified_false_safe", "wall_s")

OK = (0, 1)  # exit statuses every command here accepts (madr verify: 1 = not certified, still a result)


def run(args) -> None:
    grid = REPO / "runs" / f"grid_{args.grid_system}_101.npz"
    if not grid.exists():
        sh([MADR, "grid", args.grid_system, "--grid", "101", "--out", str(grid), "--no-progress"], OK)
    for seed in args.seeds:
        run_dir = REPO / "runs" / "certified" / f"{args.system}-{args.method}-s{seed}"
        train = [MADR, "train", args.system, "--method", args.method, "--preset", args.preset, "--seed", str(seed),
                 "--out", str(run_dir), "--no-progress"]
        if (run_dir / "summary.json").exists():
            train.append("--resume")
        sh(train, OK)
        summary = json.loads((run_dir / "summary.json").read_text())
        args.seed_now = seed
        _store(_verify_record(args, run_dir, grid, False, float(summary["wall_s"]), [" ".join(train)], {}))
    table(args)


def _verify_record(args, run_dir: Path, grid: Path, refined: bool, wall_before: float, commands: list[str],
                   extra: dict) -> dict:
    policy = getattr(args, "certify_policy", None) or args.policy
    verify = [MADR, "verify", str(run_dir), "--grid", str(grid), "--epsilon", str(args.epsilon), "--beta",
              str(args.beta), "--adversary", args.adversary, "--policy", policy, "--json", "--no-progress",
              "--n", str(args.n), "--out", str(run_dir / f"verify-{args.adversary}-{policy}")]
    mpc = getattr(args, "mpc", None) if args.adversary == "mpc" else None  # certify: the MPC adversary's N, K, H
    if mpc:
        verify += ["--mpc-samples", str(mpc[0]), "--mpc-iterations", str(mpc[1]), "--mpc-horizon", str(mpc[2])]
        verify[verify.index("--out") + 1] += f"-eps{args.epsilon:g}"
    t0 = time.perf_counter()
    m = json.loads(sh(verify, OK).stdout)
    verify_s = time.perf_counter() - t0
    t = m.get("truth", {})
    return {"system": args.system, "method": args.method, "refined": refined, "seed": args.seed_now,
            "controller": m["policy"], "adversary": m["adversary"], "epsilon": m["epsilon"], "beta": m["beta"],
            "delta": m["delta"], "k": m["k"], "n": m["n"], "certified_share": m["certified_volume"],
            "uncorrected_share": m["uncorrected_volume"], "true_safe_share": t.get("true_safe_share"),
            "recovery": t.get("recovery"), "boundary_recovery": t.get("boundary_recovery"),
            "certified_false_safe": t.get("certified_false_safe"), "wall_s": round(wall_before + verify_s, 1),
            "certified": m["certified"], "nonfinite_rollouts": m["nonfinite_rollouts"], "certificate_seed": m["seed"],
            "truth_exact": t.get("exact"), "truth_samples": t.get("n"), "band_share": t.get("band_share"),
            "truth_region_share": None if not t else 1.0 - t["outside_grid_share"], "truth_reason": t.get("reason"),
            "uncorrected_recovery": t.get("uncorrected_recovery"),
            "uncorrected_boundary_recovery": t.get("uncorrected_boundary_recovery"),
            "uncorrected_false_safe": t.get("uncorrected_false_safe"), "preset": args.preset,
            **provenance(), "date": time.strftime("%Y-%m-%d"),
            "verify_s": round(verify_s, 1), **extra, "commands": [*commands, " ".join(verify)]}


def _store(rec: dict) -> None:
    """Add or replace ``rec`` in the results file (under a lock: several benchmark processes may share it)."""
    store(RESULTS, rec, ("system", "method", "refined", "refine_labels", "refine_policy", "refine_search", "seed", "controller",
                         "adversary", "epsilon", "beta"))
    print({k: rec[k] for k in KEYS}, flush=True)


def refine(args) -> None:
    """Refine each seed's trained run (``run`` must have made it) and certify the refined value."""
    grid = REPO / "runs" / f"grid_{args.grid_system}_101.npz"
    for seed in args.seeds:
        base = REPO / "runs" / "certified" / f"{args.system}-{args.method}-s{seed}"
        tag = ("" if args.labels == "method" else f"-{args.labels}") + (f"-search{args.search}" if args.search else "")
        out = REPO / "runs" / "certified" / f"{args.system}-{args.method}-s{seed}-refined{tag}"
        cmd = [MADR, "refine", str(base), "--out", str(out), "--rounds", str(args.rounds), "--steps-per-round",
               str(args.steps_per_round), "--policy", args.policy, "--adversary", args.adversary, "--epsilon",
               str(args.epsilon), "--beta", str(args.beta), "--n", str(args.n), "--grid", str(grid), "--json",
               "--no-progress"]
        if args.target_share:
            cmd += ["--target-share", str(args.target_share)]
        if args.labels != "method":
            cmd += ["--labels", args.labels]
        if args.search:
            cmd += ["--search", str(args.search), "--search-band", str(args.search_band)]
        if (out / "refine.json").exists() or list(out.glob("checkpoint_*.npz")):
            cmd.append("--resume")
        state = json.loads(sh(cmd, OK).stdout)
        summary = json.loads((out / "summary.json").read_text())
        hist = state["history"]
        extra = {**_refine_keys(args.labels, args.policy, args.search, args.search_band), "rounds": len(hist) - 1, "selected_round": state["selected_round"],
                 "stop_reason": state["stop_reason"], "refine_wall_s": round(state["wall_s"], 1),
                 "round_certified_share": [h["certified_share"] for h in hist],
                 "round_delta": [h["delta"] for h in hist], "round_failures": [h["failures_by_region"] for h in hist]}
        args.seed_now = seed
        _store(_verify_record(args, out, grid, True, float(summary["wall_s"]), [" ".join(cmd)], extra))
    table(args)


def _refine_keys(labels: str, policy: str, search: int, search_band) -> dict:
    """The record's keys that say how a run was refined (the search's only where it searched)."""
    return {"refine_labels": labels, "refine_policy": policy,
            **({"refine_search": search, "refine_search_band": search_band} if search else {})}


def certify(args) -> None:
    """Certify runs that ``run`` / ``refine`` made against another closed loop (``--adversary mpc``: the online
    MPC adversary, N x K x H from ``--mpc``), one record each; nothing is trained."""
    grid = REPO / "runs" / f"grid_{args.grid_system}_101.npz"
    for seed in args.seeds:
        name = f"{args.system}-{args.method}-s{seed}" + (f"-{args.refined}" if args.refined else "")
        run_dir = REPO / "runs" / "certified" / name
        summary = json.loads((run_dir / "summary.json").read_text())
        extra = {}
        if args.refined:
            st = json.loads((run_dir / "refine.json").read_text())["settings"]
            extra = _refine_keys(st["labels"], st["policy"], st.get("search", 0), st.get("search_band"))
        if args.adversary == "mpc":
            extra["mpc_adversary"] = dict(zip(("samples", "iterations", "horizon_steps"), args.mpc))
        args.seed_now = seed
        _store(_verify_record(args, run_dir, grid, bool(args.refined), float(summary["wall_s"]), [], extra))
    table(args)


def _fmt(values, pct=True, digits=2):
    vals = [v for v in values if v is not None]
    if not vals:
        return "-"
    scale = 100 if pct else 1
    m, s = mean_std(vals)
    mean, sd = scale * m, scale * s if len(vals) > 1 else 0.0
    return f"{mean:.{digits}f} ± {sd:.{digits}f}" if pct else f"{mean:.3g} ± {sd:.2g}"


def _short(text: str) -> str:
    """The name a closed-loop description starts from: gradient, lookahead, online-mpc, value, mpc or a run."""
    if text.startswith("mpc:") and "(" in text:  # its size is part of the adversary
        return "mpc " + text[text.index("("):text.index(")") + 1].split(" x ")[0] + ")"
    for key, name in (("lookahead", "lookahead"), ("online-mpc", "online-mpc"), ("optimal control", "gradient"),
                      ("value:", "value"), ("mpc:", "mpc")):
        if key in text:
            return name
    return text.split(":")[0]


def table(_args=None) -> None:
    records = json.loads(RESULTS.read_text())
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        search = (f", search {r['refine_search']:,} in 0 <= V <= {r['refine_search_band']:g}"
                  if r.get("refine_search") else "")
        refined = (f"yes ({r.get('refine_labels', 'method')} labels, {r.get('refine_policy', 'gradient')} loop{search})"
                   if r["refined"] else "no")
        groups.setdefault((r["system"], r["method"], refined, r["controller"], r["adversary"], r["epsilon"],
                           r["beta"]), []).append(r)
    lines = ["# Certified safe sets against whole-box truth", "",
             "Generated by `.venv/bin/python benchmarks/certified.py table` from `benchmarks/results/certified.json` "
             "(mean ± standard deviation over seeds; shares in % of the sampling box; recovery in %).", "",
             "| system | method | refined | controller | adversary | seeds | epsilon | beta | delta | certified | "
             "uncorrected | truly safe | recovery | boundary recovery | certified false-safe | worst seed's false-safe "
             "| wall s |",
             "|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (system, method, refined, controller, adversary, eps, beta), rs in sorted(groups.items(), key=str):
        col = lambda k, pct=True: _fmt([r[k] for r in rs], pct)
        fs = [r["certified_false_safe"] for r in rs if r["certified_false_safe"] is not None]
        lines.append(f"| {system} | {method} | {refined} | {_short(controller)} | {_short(adversary)} | {len(rs)} | "
                     f"{eps:g} | {beta:g} | "
                     f"{col('delta', False)} | {col('certified_share')} | {col('uncorrected_share')} | "
                     f"{col('true_safe_share')} | {col('recovery')} | {col('boundary_recovery')} | "
                     f"{_fmt(fs, digits=4)} | {f'{100 * max(fs):.4f}' if fs else '-'} | {col('wall_s', False)} |")
    controllers = sorted({(r["controller"], r["adversary"]) for r in records})
    regions = [r["truth_region_share"] for r in records if r.get("truth_region_share") is not None]
    lines += ["", "Closed loops: " + "; ".join(f"controller {c} against adversary {a}" for c, a in controllers) + ".",
              "Certified and uncorrected shares: the certificate's own, uniform over the whole sampling box. "
              "Truly safe, recovery, boundary recovery (0 < V_grid <= 0.5) and certified false-safe: 10^6 uniform "
              "box samples against the 101^3 relative grid, over the states whose relative pose lies inside the "
              "grid" + (f" ({100 * min(regions):.1f}-{100 * max(regions):.1f}% of the box; the rest are cars "
                        f"more than 4 m apart on an axis, where the grid clamps)" if regions else "") + ".",
              f"Machine: {records[-1]['machine']}."]
    out = REPO / "benchmarks" / "results" / "certified.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--system", default="dubins6d_nowalls")
    r.add_argument("--grid-system", default="dubins6d", help="the grid's system (one grid serves both Dubins games)")
    r.add_argument("--method", default="vanilla")
    r.add_argument("--preset", default="quick")
    r.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    r.add_argument("--epsilon", type=float, default=1e-3)
    r.add_argument("--beta", type=float, default=1e-10)
    r.add_argument("--adversary", default="value")
    r.add_argument("--policy", default="gradient")
    r.add_argument("--n", type=int, default=100_000)
    r.set_defaults(func=run)
    f = sub.add_parser("refine")
    for a, d in (("--system", "dubins6d_nowalls"), ("--grid-system", "dubins6d"), ("--method", "vanilla"),
                 ("--preset", "quick"), ("--adversary", "value"), ("--policy", "gradient")):
        f.add_argument(a, default=d)
    f.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    f.add_argument("--epsilon", type=float, default=1e-3)
    f.add_argument("--beta", type=float, default=1e-10)
    f.add_argument("--n", type=int, default=100_000)
    f.add_argument("--rounds", type=int, default=8)
    f.add_argument("--steps-per-round", type=int, default=500)
    f.add_argument("--target-share", type=float)
    f.add_argument("--labels", default="method", help="madr refine --labels: method or outcome")
    f.add_argument("--search", type=int, default=0, help="madr refine --search: band rollouts per round")
    f.add_argument("--search-band", type=float, default=0.1)
    f.add_argument("--certify-policy", help="the certificate's controller (default: the refinement's --policy)")
    f.set_defaults(func=refine)
    c = sub.add_parser("certify", help="certify existing runs against another adversary or at other levels")
    for a, d in (("--system", "dubins6d_nowalls"), ("--grid-system", "dubins6d"), ("--method", "madr"),
                 ("--preset", "quick"), ("--adversary", "mpc"), ("--policy", "gradient")):
        c.add_argument(a, default=d)
    c.add_argument("--refined", default="", help="the refined run's suffix, e.g. refined-outcome-search20000")
    c.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    c.add_argument("--epsilon", type=float, default=0.02)
    c.add_argument("--beta", type=float, default=1e-6)
    c.add_argument("--n", type=int, default=1_500)
    c.add_argument("--mpc", type=int, nargs=3, default=[50, 5, 10], metavar=("N", "K", "H"))
    c.set_defaults(func=certify)
    sub.add_parser("table").set_defaults(func=table)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
