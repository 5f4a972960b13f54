"""How a learned evader's capture rate compares with the grid's own evaders on the same states.

    .venv/bin/python benchmarks/capture_floor.py RUN_DIR [RUN_DIR ...] [--n 500] [--seed 1] \\
        [--out benchmarks/frontier/capture_floor]

``capture_vs_dp`` in the frontier table counts failures (capture or arena exit) of a run's evader against
the DP pursuer from 100 near states (0 < V_DP < 0.1, seed 0): a binomial count with a standard error of
about 4.5 pp at 25%, and the same 100 states for every run. This draws ``--n`` fresh near states (``--seed``,
not the table's 0) and plays, from each, the grid's gradient evader with walls (``dp-walls``, the gradient
of min(V_DP, wall distance), what the table's reference row calls 25%), the grid's lookahead evader with
walls, and each run's gradient evader (tau = T, the table's) and lookahead evader (hold 0.2 s) against the
same DP pursuer, 3 s, RK4 at dt 0.05 s. Per run and evader: the capture rate and the paired difference
from ``dp-walls`` on the same states, with its standard error (sample sd of the per-state differences /
sqrt(n)). Per variant (the run directory's name up to ``_seed``): mean +- sample sd over its runs.
Writes ``OUT.md`` and ``OUT.json``. Runs must be of ``dubins6d``.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.frontier import GRID, SYSTEM, Evaluator, ensure_grid  # noqa: E402
from benchmarks.harness import REPO, fmt, mean_std, se_mean  # noqa: E402


def paired(caught: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Mean and standard error (pp) of the per-state difference caught - ref."""
    d = caught.astype(float) - ref.astype(float)
    return 100.0 * d.mean(), se_mean(d, 100.0)


def variant_of(run: Path) -> str:
    return re.sub(r"_seed\d+$", "", run.name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--n", type=int, default=500, help="near initial states (default 500)")
    ap.add_argument("--seed", type=int, default=1, help="their seed (default 1; the frontier table uses 0)")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "frontier" / "capture_floor")
    args = ap.parse_args(argv)
    if args.n < 10:
        ap.error(f"--n must be >= 10 near states, got {args.n}")
    from madr.files import atomic_write_text
    from madr.policies import value_lookahead_player, value_player
    from madr.training import load_value

    values = {}
    for run in args.runs:
        if not (run / "config.yaml").exists():
            ap.error(f"{run}: not a run directory (no config.yaml)")
        values[run] = load_value(run)
        if values[run].system.name != SYSTEM:
            ap.error(f"{run}: a {values[run].system.name} run; this compares {SYSTEM} evaders with its grid")
    ensure_grid()
    t0 = time.time()
    ev = Evaluator(args.n, args.seed)
    grid_evaders = ev.grid_evaders()
    refs = {name: ev.caught(grid_evaders[name]) for name in ("dp-walls", "dp-walls-lookahead")}
    records = []
    for run, tv in values.items():
        for evader, player in (("gradient", value_player(tv, "evader")),
                               ("lookahead", value_lookahead_player(tv, "evader"))):
            c = ev.caught(player)
            d, se = paired(c, refs["dp-walls"])
            records.append({"run": str(run), "variant": variant_of(run), "evader": evader,
                            "capture": 100.0 * c.mean(), "diff_vs_dp_walls": d, "se": se})
            print(f"[{time.strftime('%H:%M:%S')}] {run.name} {evader}: {records[-1]['capture']:.1f}% "
                  f"({d:+.1f} pp vs dp-walls, SE {se:.1f})", flush=True)
    lines = [f"Capture rates (%) against the DP pursuer from {args.n} near states (0 < V_DP < 0.1, seed "
             f"{args.seed}), 3 s, RK4 at dt 0.05 s; paired difference from the grid's gradient evader with walls "
             f"on the same states, with its standard error. Grid: {GRID.name}. Regenerate: "
             f"`.venv/bin/python benchmarks/capture_floor.py {' '.join(str(r) for r in args.runs)} --n {args.n} "
             f"--seed {args.seed}` ({time.time() - t0:.0f} s here).", "",
             f"Grid evaders: dp-walls (gradient) {100 * refs['dp-walls'].mean():.1f}%, dp-walls-lookahead "
             f"{100 * refs['dp-walls-lookahead'].mean():.1f}%.", "",
             "| run | evader | capture % | vs dp-walls (pp) | SE |", "|---|---|---:|---:|---:|"]
    for r in records:
        lines.append(f"| {Path(r['run']).name} | {r['evader']} | {r['capture']:.1f} | {r['diff_vs_dp_walls']:+.1f} | "
                     f"{r['se']:.1f} |")
    lines += ["", "Per variant, mean ± sample sd over its runs:", "",
              "| variant | evader | runs | capture % | vs dp-walls (pp) |", "|---|---|---:|---:|---:|"]
    for v in dict.fromkeys(r["variant"] for r in records):
        for evader in ("gradient", "lookahead"):
            rs = [r for r in records if r["variant"] == v and r["evader"] == evader]
            cap, dif = mean_std([r["capture"] for r in rs]), mean_std([r["diff_vs_dp_walls"] for r in rs])
            lines.append(f"| {v} | {evader} | {len(rs)} | {fmt(*cap, 1)} | {fmt(*dif, 1, sign=True)} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(f"{args.out}.md"), "\n".join(lines) + "\n")
    atomic_write_text(Path(f"{args.out}.json"), json.dumps(
        {"n": args.n, "seed": args.seed, "grid": {k: 100.0 * v.mean() for k, v in refs.items()},
         "records": records}, indent=1) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
