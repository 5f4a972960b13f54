"""Value quality per CPU-minute on Dubins: methods x variants x budgets x seeds against the grid.

    .venv/bin/python benchmarks/frontier.py --budgets quick --variants vanilla,madr --seeds 0,1,2
    .venv/bin/python benchmarks/frontier.py --report          # table and figure from results.json only

Each (variant, budget, seed) is trained once into ``runs/frontier/<budget>/<variant>_seed<seed>`` (a
finished run is reused, an interrupted one resumed) and evaluated into one record of
``benchmarks/frontier/results.json``; a record already there is not recomputed, so an interrupted
sweep continues where it stopped. A budget is a preset (``quick``, ``medium``); a variant is a method
and config overrides (``benchmarks/variants/dubins6d.yaml``: each variant's name, method, overrides and
what it tests; its ``comparisons`` are the table's). Per record: the BRT metrics on the paper's slice
(cell-centred 121 x 121 x 72 lattice, tau = T = 3 s) against the 101-point grid (built if missing), and
``capture_vs_dp``: the capture rate (%) of the run's evader (its value's gradient at tau = T) against
the DP pursuer from the 100 "near" initial states (0 < V_DP < 0.1, seed 0), 3 s, RK4 at dt 0.05 s;
``capture_vs_dp_lookahead``: the same for the value's one-step minimax lookahead evader
(``policies.value_lookahead_player``, hold 0.2 s), added to older records on the next run or ``--report``.
Writes ``table.md`` (mean +- sample standard deviation per row, and the comparisons) and
``frontier.png`` (safe-set and unsafe-set IOU against training wall time).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness import (REPO, difference, fmt, load_results, load_variants, mean_std, percent,  # noqa: E402
                                provenance, save_results, scale_overrides)

OUT = REPO / "benchmarks" / "frontier"
GRID = REPO / "runs" / "grid_dubins_101.npz"
SYSTEM = "dubins6d"

# name -> Variant (method, overrides, description), in the table's order; the comparisons the table tests as
# (variant, against) pairs: benchmarks/variants/dubins6d.yaml.
VARIANTS_FILE = load_variants(SYSTEM)
VARIANTS = VARIANTS_FILE.variants
COMPARISONS = VARIANTS_FILE.comparisons
BUDGETS = ("quick", "medium")
METRICS = ("iou", "iou_unsafe", "learned_unsafe_volume", "grid_unsafe_volume", "false_safe", "false_unsafe")


def madr_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "madr.cli", *args]


def resolve_overrides(overrides, budget: str) -> list[str]:
    """``field=2x`` scales the preset's value of ``field``; other overrides pass unchanged."""
    from madr.training.config import load_preset

    return scale_overrides(overrides, load_preset(SYSTEM, budget).to_dict())


def ensure_grid() -> None:
    if not GRID.exists():
        GRID.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(madr_cmd("grid", SYSTEM, "--grid", "101", "--out", str(GRID), "--no-progress"), check=True)


def train_once(run: Path, system: str, method: str, preset: str, seed: int, overrides: list[str]) -> Path:
    """``madr train`` into ``run`` unless it finished there; an interrupted run is resumed from its last
    checkpoint, one stopped before its first checkpoint started again (madr refuses a fresh run in it).
    The log goes to ``<run>.log`` beside it."""
    if (run / "summary.json").exists():
        return run
    cmd = madr_cmd("train", system, "--method", method, "--preset", preset, "--seed", str(seed), "--out", str(run),
                   "--no-progress")
    for item in overrides:
        cmd += ["--set", item]
    if (run / "config.yaml").exists():
        from madr.training.checkpoint import list_checkpoints

        if list_checkpoints(run):
            cmd.append("--resume")
        else:
            shutil.rmtree(run)
    run.parent.mkdir(parents=True, exist_ok=True)
    print(f"[{time.strftime('%H:%M:%S')}] train {system} {preset} {run.name}", flush=True)
    with open(run.parent / f"{run.name}.log", "a") as log:
        subprocess.run(cmd, check=True, stdout=log, stderr=subprocess.STDOUT)
    return run


def train_run(variant: str, budget: str, seed: int) -> Path:
    v = VARIANTS[variant]
    run = REPO / "runs" / "frontier" / budget / f"{variant}_seed{seed}"
    return train_once(run, SYSTEM, v.method, budget, seed, resolve_overrides(v.overrides, budget))


class Evaluator:
    """The grid, the slice and the DP pursuer, loaded once per sweep; ``n`` near states drawn with ``seed``
    (the table's protocol: 100, seed 0)."""

    def __init__(self, n: int = 100, seed: int = 0):
        from madr.evaluate.matchup import initial_states
        from madr.grid import GridSolution
        from madr.policies import grid_player
        from madr.systems import make_system

        self.grid = GridSolution.load(GRID)
        self.system = make_system(SYSTEM)
        self.x0, _ = initial_states(self.system, "near", n, seed, self.grid)
        self.dp_pursuer = grid_player(self.system, self.grid, "pursuer")

    def caught(self, evader) -> np.ndarray:
        """(n,) bool: ``evader`` fails (capture or arena exit) against the DP pursuer from each near state within
        the 3 s game, RK4 at dt 0.05 s."""
        from madr.simulate import simulate

        res = simulate(self.system, evader, self.dp_pursuer, self.x0, self.system.horizon, 0.05, record=False)
        return np.isfinite(np.asarray(res.failure_time))

    def capture_vs_dp(self, evader) -> float:
        """Capture rate (%) of ``evader`` against the DP pursuer from the near states."""
        return float(100.0 * self.caught(evader).mean())

    def grid_evaders(self) -> dict:
        """The grid's own evaders: ``dp`` (the wall-free relative value's gradient), ``dp-walls`` (the gradient
        of min(V_DP, wall distance)) and ``dp-walls-lookahead`` (the lookahead evader on that value)."""
        from madr.policies import grid_lookahead_player, grid_player

        return {"dp": grid_player(self.system, self.grid, "evader"),
                "dp-walls": grid_player(self.system, self.grid, "evader", walls=True),
                "dp-walls-lookahead": grid_lookahead_player(self.system, self.grid, "evader", walls=True)}

    def references(self) -> dict:
        """The grid's own evaders on the same protocol: what ``capture_vs_dp`` is for an exact value."""
        return {name: self.capture_vs_dp(evader) for name, evader in self.grid_evaders().items()}

    def lookahead_capture(self, tv) -> float:
        from madr.policies import value_lookahead_player

        return self.capture_vs_dp(value_lookahead_player(tv, "evader"))

    def record(self, run: Path, variant: str, budget: str, seed: int) -> dict:
        from madr.evaluate.brt import brt_metrics
        from madr.policies import value_player
        from madr.training import load_value

        tv = load_value(run)
        m = brt_metrics(tv, self.grid)
        summary = json.loads((run / "summary.json").read_text())
        return {"system": SYSTEM, "method": tv.config.method, "variant": variant, "budget": budget, "seed": seed,
                "wall_s": round(float(summary["wall_s"]), 1),
                "mpc_generation_s": summary.get("mpc_generation_s", 0.0),
                **{k: m[k] for k in METRICS},
                "capture_vs_dp": self.capture_vs_dp(value_player(tv, "evader")),
                "capture_vs_dp_lookahead": self.lookahead_capture(tv),
                "steps": tv.step, "resolution": m["resolution"], "tau": m["tau"], **provenance()}


def key(r: dict) -> tuple:
    return r["system"], r["variant"], r["budget"], r["seed"]


def groups(records: list[dict]) -> dict:
    out: dict = {}
    for r in records:
        out.setdefault((r["budget"], r["variant"]), []).append(r)
    return out


def comparison(a: list[dict], b: list[dict], field: str = "iou") -> tuple[float, float]:
    """``difference`` of ``field`` between two groups of records."""
    return difference([r[field] for r in a], [r[field] for r in b])


def table(records: list[dict]) -> str:
    g = groups(records)
    order = [(b, v) for b in BUDGETS for v in VARIANTS if (b, v) in g]
    lines = ["| budget | variant | method | seeds | wall s | safe IOU | unsafe IOU | unsafe volume (grid) | "
             "false safe | false unsafe | capture vs DP % | capture, lookahead evader % |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for b, v in order:
        rs = g[(b, v)]
        col = lambda f: mean_std([r[f] for r in rs])
        grid_vol = rs[0]["grid_unsafe_volume"]
        lines.append(
            f"| {b} | {v} | {rs[0]['method']} | {len(rs)} | {fmt(*col('wall_s'), 0)} | {fmt(*col('iou'), 4)} | "
            f"{fmt(*col('iou_unsafe'), 3)} | {percent(*col('learned_unsafe_volume'))} ({percent(grid_vol)}) | "
            f"{percent(*col('false_safe'))} | {percent(*col('false_unsafe'))} | "
            f"{fmt(*col('capture_vs_dp'), 1)} | {fmt(*col('capture_vs_dp_lookahead'), 1)} |")
    lines += ["", "Comparisons (difference of mean safe-set IOU, its standard error, and whether it exceeds two; "
                  "capture rates likewise):", "",
              "| budget | variant | against | seeds | Δ safe IOU | SE | > 2 SE | Δ capture vs DP (pp) | SE | "
              "Δ capture, lookahead (pp) | SE |",
              "|---|---|---|---|---:|---:|---|---:|---:|---:|---:|"]
    for b in BUDGETS:
        for a, base in COMPARISONS:
            if (b, a) in g and (b, base) in g:
                d, se = comparison(g[(b, a)], g[(b, base)])
                dc, sec = comparison(g[(b, a)], g[(b, base)], "capture_vs_dp")
                dl, sel = comparison(g[(b, a)], g[(b, base)], "capture_vs_dp_lookahead")
                verdict = "-" if math.isnan(se) else ("yes" if d > 2 * se else "no")
                lines.append(f"| {b} | {a} | {base} | {len(g[(b, a)])} vs {len(g[(b, base)])} | {d:+.4f} | "
                             f"{se:.4f} | {verdict} | {dc:+.1f} | {sec:.1f} | {dl:+.1f} | {sel:.1f} |")
    return "\n".join(lines)


def figure(records: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = groups(records)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    colours = dict(zip(VARIANTS, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 2))
    markers = {"quick": "o", "medium": "s"}
    for (b, v), rs in sorted(g.items()):
        for ax, f in zip(axes, ("iou", "iou_unsafe", "capture_vs_dp")):
            w = [r["wall_s"] / 60 for r in rs]
            y = [r[f] for r in rs]
            ax.scatter(w, y, color=colours[v], marker=markers.get(b, "x"), alpha=0.35, s=18)
            ax.errorbar(np.mean(w), np.mean(y), yerr=np.std(y, ddof=1) if len(y) > 1 else None,
                        color=colours[v], marker=markers.get(b, "x"), ms=7, capsize=3,
                        label=f"{v} ({b}, {len(rs)} seeds)" if f == "iou" else None)
    for ax, title in zip(axes, ("safe-set IOU vs grid", "unsafe-set IOU vs grid", "capture rate vs DP pursuer (%)")):
        ax.set_xlabel("training wall time (min, 2 CPU cores)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("dubins6d: value quality per CPU-minute (means ± std over seeds; faint: single seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def reference_rates(results: Path, evaluator: Evaluator | None = None) -> dict:
    """``reference.json`` beside the results (computed once): the DP evaders' capture rates."""
    path = results.parent / "reference.json"
    if not path.exists() or "dp-walls-lookahead" not in json.loads(path.read_text()):
        from madr.files import atomic_write_text

        atomic_write_text(path, json.dumps((evaluator or Evaluator()).references(), indent=1) + "\n")
    return json.loads(path.read_text())


def backfill(results: Path, evaluator: Evaluator | None = None) -> Evaluator | None:
    """Add ``capture_vs_dp_lookahead`` to records made before it existed (their runs must still be on disk)."""
    from madr.training import load_value

    for r in load_results(results):
        if "capture_vs_dp_lookahead" in r:
            continue
        evaluator = evaluator or Evaluator()
        run = REPO / "runs" / "frontier" / r["budget"] / f"{r['variant']}_seed{r['seed']}"
        r = {**r, "capture_vs_dp_lookahead": evaluator.lookahead_capture(load_value(run))}
        save_results(results, [x for x in load_results(results) if key(x) != key(r)] + [r])
        print(f"[{time.strftime('%H:%M:%S')}] lookahead capture {r['budget']} {r['variant']} seed {r['seed']}: "
              f"{r['capture_vs_dp_lookahead']:.0f}% (gradient evader {r['capture_vs_dp']:.0f}%)", flush=True)
    return evaluator


def report(results: Path, evaluator: Evaluator | None = None) -> None:
    from madr.policies import LOOKAHEAD_HOLD

    evaluator = backfill(results, evaluator)
    records = load_results(results)
    if not records:
        raise SystemExit(f"no records in {results}")
    ref = reference_rates(results, evaluator)
    text = (f"# dubins6d frontier: {len(records)} runs\n\nRegenerate: `.venv/bin/python benchmarks/frontier.py "
            f"--budgets ... --variants ... --seeds ...` (see benchmarks/README.md). Machine: "
            f"{platform.machine()}, {os.cpu_count()} cores. Slice: cell-centred 121 x 121 x 72 at tau = 3 s; "
            f"grid: 101 points, [-4, 4]^2. Means ± sample standard deviation over seeds. "
            f"Reference for the capture column, the grid's own evaders on the same states: DP (wall-free "
            f"relative value) {ref['dp']:.0f}%, DP with walls (gradient of min(V_DP, wall distance)) "
            f"{ref['dp-walls']:.0f}%, and the lookahead evader (hold {LOOKAHEAD_HOLD:g} s) on the DP value with walls "
            f"{ref['dp-walls-lookahead']:.0f}%.\n\n{table(records)}\n")
    (results.parent / "table.md").write_text(text)
    figure(records, results.parent / "frontier.png")
    print(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", default="quick", help=f"comma-separated presets ({', '.join(BUDGETS)})")
    ap.add_argument("--variants", default="vanilla,madr", help=f"comma-separated ({', '.join(VARIANTS)})")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--results", default=str(OUT / "results.json"))
    ap.add_argument("--report", action="store_true", help="only rewrite table.md and frontier.png")
    args = ap.parse_args()
    results = Path(args.results)
    if args.report:
        return report(results)
    budgets, variants = args.budgets.split(","), args.variants.split(",")
    for name, allowed, given in (("--budgets", BUDGETS, budgets), ("--variants", VARIANTS, variants)):
        bad = [x for x in given if x not in allowed]
        if bad:
            ap.error(f"{name}: unknown {', '.join(bad)} (allowed: {', '.join(allowed)})")
    seeds = [int(s) for s in args.seeds.split(",")]
    ensure_grid()
    evaluator = None
    for budget in budgets:
        for seed in seeds:
            for variant in variants:
                records = load_results(results)
                done = {key(r) for r in records}
                if (SYSTEM, variant, budget, seed) in done:
                    continue
                run = train_run(variant, budget, seed)
                evaluator = evaluator or Evaluator()
                rec = evaluator.record(run, variant, budget, seed)
                records = [r for r in load_results(results) if key(r) != key(rec)] + [rec]
                save_results(results, records)
                print(f"[{time.strftime('%H:%M:%S')}] {budget} {variant} seed {seed}: wall {rec['wall_s']:.0f} s, "
                      f"IOU {rec['iou']:.4f}, unsafe IOU {rec['iou_unsafe']:.3f}, "
                      f"capture vs DP {rec['capture_vs_dp']:.0f}%", flush=True)
    report(results, evaluator)


if __name__ == "__main__":
    main()
