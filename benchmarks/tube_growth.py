"""How the learned Dubins tube grows with time-to-go, against the grid's, over the frontier's runs.

    .venv/bin/python benchmarks/tube_growth.py --budget medium \
        --variants vanilla-band-lfeat,madr-focus-lfeat,madr-focus-lfeat-margin --seeds 0,1,2

The true unsafe set on the paper's slice stops growing after about 1.2 s (the pursuer's capture tube
saturates); a learned value that keeps lowering V with tau grows a tube the grid does not have. For each
run ``runs/frontier/<budget>/<variant>_seed<seed>`` (trained by ``benchmarks/frontier.py``) and each stored
grid time ``tau``: the learned and grid unsafe volumes, safe-set IOU, unsafe IOU and the false-safe /
false-unsafe fractions on the cell-centred slice (``madr.evaluate.brt.brt_metrics``). Writes
``benchmarks/frontier/tube_growth.md`` (mean +- sample std over seeds) and ``tube_growth.png``
(unsafe volume and safe IOU against tau, one line per variant, the grid's volume dashed).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.frontier import GRID, OUT  # noqa: E402
from benchmarks.harness import REPO, fmt, mean_std  # noqa: E402

TAUS = (0.6, 1.2, 1.8, 2.4, 2.7, 3.0)
COLUMNS = ("learned_unsafe_volume", "iou", "iou_unsafe", "false_safe", "false_unsafe")


def profile(run: Path, grid, taus) -> list[dict]:
    from madr.evaluate.brt import brt_metrics
    from madr.training import load_value

    tv = load_value(run)
    return [brt_metrics(tv, grid, tau=t) for t in taus]


def table(rows: dict, taus, grid_volume: dict) -> str:
    lines = ["| variant | seeds | tau s | grid unsafe % | learned unsafe % | safe IOU | unsafe IOU | false safe % | "
             "false unsafe % |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for variant, per_seed in rows.items():
        for i, t in enumerate(taus):
            col = lambda k, s=1.0: [s * r[i][k] for r in per_seed]
            lines.append(
                f"| {variant} | {len(per_seed)} | {t:g} | {100 * grid_volume[t]:.2f} | "
                f"{fmt(*mean_std(col('learned_unsafe_volume', 100.0)), 2)} | {fmt(*mean_std(col('iou')), 4)} | "
                f"{fmt(*mean_std(col('iou_unsafe')), 4)} | {np.mean(col('false_safe', 100.0)):.2f} | "
                f"{np.mean(col('false_unsafe', 100.0)):.2f} |")
    return "\n".join(lines)


def figure(rows: dict, taus, grid_volume: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for variant, per_seed in rows.items():
        vol = np.array([[100 * r[i]["learned_unsafe_volume"] for i in range(len(taus))] for r in per_seed])
        iou = np.array([[r[i]["iou"] for i in range(len(taus))] for r in per_seed])
        for ax, y in ((a, vol), (b, iou)):
            ax.errorbar(taus, y.mean(0), yerr=y.std(0, ddof=1) if len(y) > 1 else None, marker="o", capsize=3,
                        label=f"{variant} ({len(y)} seeds)")
    a.plot(taus, [100 * grid_volume[t] for t in taus], "k--", label="grid (DP)")
    a.set(xlabel="time-to-go tau (s)", ylabel="unsafe volume of the slice (%)", title="tube growth")
    b.set(xlabel="time-to-go tau (s)", ylabel="safe-set IOU vs grid", title="safe-set IOU")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", default="medium")
    ap.add_argument("--variants", default="vanilla-band-lfeat,madr-focus-lfeat")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--taus", default=",".join(map(str, TAUS)), help="comma list of stored grid times (s)")
    ap.add_argument("--out", default=str(OUT / "tube_growth"), help="path stem for .md, .png and .json")
    ap.add_argument("--reuse", help="an earlier tube_growth .json: a variant it holds whose runs are not here "
                                    "is taken from it with its own seeds (same budget and times; the runs are "
                                    "deterministic)")
    args = ap.parse_args()

    from madr.grid import GridSolution

    grid = GridSolution.load(GRID)
    taus = [float(t) for t in args.taus.split(",")]
    stored = [t for t in taus if np.min(np.abs(grid.taus - t)) > 1e-6]
    if stored:
        ap.error(f"--taus: {stored} not stored in the grid (stored: {np.round(grid.taus, 3).tolist()})")
    seeds = [int(s) for s in args.seeds.split(",")]
    earlier = json.loads(Path(args.reuse).read_text()) if args.reuse else None
    if earlier and (earlier["budget"] != args.budget or not np.allclose(earlier["taus"], taus)):
        ap.error(f"--reuse: {args.reuse} holds budget {earlier['budget']} at {earlier['taus']}, "
                 f"not {args.budget} at {taus}")
    rows, grid_volume, reused, run_seeds = {}, {}, [], {}
    for variant in args.variants.split(","):
        missing = any(not (REPO / "runs" / "frontier" / args.budget / f"{variant}_seed{s}" / "summary.json").exists()
                      for s in seeds)
        if missing and earlier and variant in earlier["runs"]:
            rows[variant] = earlier["runs"][variant]
            # Files written before seeds were recorded hold seeds 0, 1, ... in order.
            run_seeds[variant] = earlier.get("seeds", {}).get(variant, list(range(len(rows[variant]))))
            grid_volume.update(dict(zip(taus, earlier["grid_unsafe_volume"])))
            reused.append(variant)
            continue
        per_seed = []
        for seed in seeds:
            run = REPO / "runs" / "frontier" / args.budget / f"{variant}_seed{seed}"
            if not (run / "summary.json").exists():
                ap.error(f"--variants: {run} is not a finished run (train it with benchmarks/frontier.py)")
            ms = profile(run, grid, taus)
            grid_volume.update({t: m["grid_unsafe_volume"] for t, m in zip(taus, ms)})
            per_seed.append(ms)
            print(f"{variant} seed {seed}: " + ", ".join(
                f"{t:g} s {100 * m['learned_unsafe_volume']:.2f}%/{m['iou']:.4f}" for t, m in zip(taus, ms)),
                flush=True)
        rows[variant], run_seeds[variant] = per_seed, seeds
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    md = (f"# Dubins tube growth, {args.budget} budget\n\nRegenerate: `.venv/bin/python benchmarks/tube_growth.py "
          f"--budget {args.budget} --variants {args.variants} --seeds {args.seeds}"
          f"{f' --reuse {args.reuse}' if args.reuse else ''}"
          f"{f' --out {args.out}' if args.out != str(OUT / 'tube_growth') else ''}`. Machine: "
          f"{platform.machine()}, {os.cpu_count()} cores. Slice: cell-centred 121 x 121 x 72; grid: "
          f"101 points, [-4, 4]^2. Means ± sample standard deviation over seeds."
          + (f" Taken from `{Path(args.reuse).name}`, not re-evaluated: {', '.join(reused)}." if reused else "")
          + "\n\n"
          f"{table(rows, taus, grid_volume)}\n")
    out.with_suffix(".md").write_text(md)
    out.with_suffix(".json").write_text(json.dumps(
        {"budget": args.budget, "taus": taus, "grid_unsafe_volume": [grid_volume[t] for t in taus], "seeds": run_seeds,
         "runs": {v: [[{k: m[k] for k in COLUMNS} for m in ms] for ms in per] for v, per in rows.items()}},
        indent=1) + "\n")
    figure(rows, taus, grid_volume, out.with_suffix(".png"))
    print(md)


if __name__ == "__main__":
    main()
