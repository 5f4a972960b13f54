"""13D quadrotor cross-play over seeds: the best Dubins configuration against vanilla with the same collocation.

    .venv/bin/python benchmarks/quad_seeds.py --seeds 0,1,2 [--variants vanilla-band,madr-focus] [--n 20000]
    .venv/bin/python benchmarks/quad_seeds.py --report

For each seed, each variant (a method and config overrides, ``benchmarks/variants/dubins6d.yaml``: the
names of ``benchmarks/frontier.py``; a ``FIELD=Nx`` override is passed as written, not scaled) is
trained on the ``quick`` preset into ``runs/quad_seeds/<variant>_seed<seed>`` (reused when finished,
resumed when interrupted), and one ISAACS run (``runs/quad_seeds/isaacs_seed0``, quick preset) is the
shared third player. Then ``quad_cross.cross_play``: every controller against every disturbance from
``--n`` uniform box states all of that seed's runs call safe, RK4 at dt 0.005 s for T = 1 s. One record
per seed in ``benchmarks/quad_seeds/results.json`` (an interrupted sweep continues); ``table.md``: mean ±
sample standard deviation over seeds of every cell, of each controller's worst case, and the difference
of the worst cases with its standard error.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.frontier import train_once  # noqa: E402
from benchmarks.harness import REPO, difference, fmt, load_results, load_variants, mean_std, save_results  # noqa: E402
from benchmarks.quad_cross import cross_play  # noqa: E402

# The frontier's variants (benchmarks/variants/dubins6d.yaml), trained here on the quadrotor.
VARIANTS = load_variants("dubins6d").variants
OUT = REPO / "benchmarks" / "quad_seeds"
RUNS = REPO / "runs" / "quad_seeds"
SYSTEM = "quadrotor13d"
OPPONENT = "isaacs"


def train(name: str, method: str, overrides: list[str], seed: int) -> tuple[Path, float]:
    """Train (or reuse, or resume) one quick run; returns its directory and training wall time (s)."""
    run = train_once(RUNS / f"{name}_seed{seed}", SYSTEM, method, "quick", seed, overrides)
    return run, float(json.loads((run / "summary.json").read_text())["wall_s"])


def record(seed: int, variants: list[str], n: int) -> dict:
    from madr.training import load_value

    runs, walls = {}, {}
    for v in variants:
        path, walls[v] = train(v, VARIANTS[v].method, list(VARIANTS[v].overrides), seed)
        runs[v] = load_value(path)
    path, walls[OPPONENT] = train(OPPONENT, "isaacs", [], 0)
    runs[OPPONENT] = load_value(path)
    out = cross_play(runs, n=n, dt=0.005, seed=seed)
    return {"system": SYSTEM, "seed": seed, "variants": variants, "opponent": f"{OPPONENT}_seed0",
            "train_wall_s": walls, **out}


def table(recs: list[dict]) -> str:
    """Mean ± std over the records (seeds) of one player set."""
    names = recs[0]["variants"] + [OPPONENT]
    cell = lambda cu, cd, i: mean_std([r["rates"][cu][cd][i] for r in recs])
    worst = {cu: [min(r["rates"][cu][cd][0] for cd in names) for r in recs] for cu in names}
    worst_fast = {cu: [min(r["rates"][cu][cd][1] for cd in names) for r in recs] for cu in names}
    lines = [f"Seeds {', '.join(str(r['seed']) for r in recs)}; per seed {recs[0]['n']:,} states all runs call safe "
             f"(box share {fmt(*mean_std([100 * r['box_share'] for r in recs]), 1)}%; high-speed subset "
             f"{fmt(*mean_std([r['n_fast'] for r in recs]), 0)}). Safe rate (%), rows controller, columns "
             f"disturbance, mean ± std over seeds; in brackets the high-speed subset. The {OPPONENT} run is seed 0 "
             f"in every column and row.", "",
             "| controller \\ disturbance | " + " | ".join(names) + " | worst | worst (high-speed) | train wall s |",
             "|---|" + "---:|" * (len(names) + 3)]
    for cu in names:
        cells = [f"{fmt(*cell(cu, cd, 0), 2)} ({fmt(*cell(cu, cd, 1), 2)})" for cd in names]
        lines.append(f"| {cu} | " + " | ".join(cells) + f" | {fmt(*mean_std(worst[cu]), 2)} | "
                     f"{fmt(*mean_std(worst_fast[cu]), 2)} | {fmt(*mean_std([r['train_wall_s'][cu] for r in recs]), 0)} |")
    lines += ["", "Differences of each controller's worst case (overall and high-speed), with the standard error "
                  "sqrt(s_a^2/n_a + s_b^2/n_b):", "",
              "| controller | against | Δ worst (pp) | SE | Δ worst high-speed (pp) | SE |", "|---|---|---:|---:|---:|---:|"]
    b = names[0]
    for a in names[1:]:
        (d, se), (df, sef) = difference(worst[a], worst[b]), difference(worst_fast[a], worst_fast[b])
        lines.append(f"| {a} | {b} | {d:+.2f} | {se:.2f} | {df:+.2f} | {sef:.2f} |")
    return "\n".join(lines)


def report(results: Path) -> None:
    records = load_results(results)
    if not records:
        raise SystemExit(f"no records in {results}")
    sets: dict = {}
    for r in records:
        sets.setdefault(tuple(r["variants"]), []).append(r)
    text = (f"# quadrotor13d cross-play over seeds\n\nMachine: {platform.machine()}, {os.cpu_count()} cores. "
            f"Quick presets; RK4 dt 0.005 s for 1 s.\n")
    for variants, recs in sets.items():
        text += (f"\n## {', '.join(variants)} and {OPPONENT}\n\nRegenerate: `.venv/bin/python benchmarks/quad_seeds.py "
                 f"--seeds {','.join(str(r['seed']) for r in recs)} --variants {','.join(variants)}`.\n\n"
                 f"{table(recs)}\n")
    (results.parent / "table.md").write_text(text)
    print(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--variants", default="vanilla-band,madr-focus",
                    help=f"comma-separated, the first is the baseline ({', '.join(VARIANTS)})")
    ap.add_argument("--n", type=int, default=20_000)
    ap.add_argument("--results", default=str(OUT / "results.json"))
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args()
    results = Path(args.results)
    if args.report:
        return report(results)
    variants = args.variants.split(",")
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        ap.error(f"--variants: unknown {', '.join(bad)} (allowed: {', '.join(VARIANTS)})")
    for seed in (int(s) for s in args.seeds.split(",")):
        if any(r["seed"] == seed and r["variants"] == variants for r in load_results(results)):
            continue
        rec = record(seed, variants, args.n)
        save_results(results, [r for r in load_results(results)
                               if not (r["seed"] == seed and r["variants"] == variants)] + [rec])
        worst = {k: min(v[0] for v in row.values()) for k, row in rec["rates"].items()}
        print(f"[{time.strftime('%H:%M:%S')}] seed {seed}: worst-case safe rate "
              + ", ".join(f"{k} {w:.2f}%" for k, w in worst.items()), flush=True)
    report(results)


if __name__ == "__main__":
    main()
