"""A 20D matchup that ranks pursuers (issue 28, part 3): drone20d from near-capture starts, 3 seeds.

Uniform in-arena starts capture nothing but the walls (the earlier 20D table: 1-2 downwash captures per cell,
pursuer columns within 2 points). Here every seed's starts are ``--initial near`` by a learned value (0 < V(x,
T) < 0.1 with the pursuer's downwash nearer than the walls by 0.5 m; `madr matchup --initial-value`), the value
of the method least exploitable in ``benchmarks/results/exploitability.json`` (``--starts-method``), the same
seed's run. Each seed plays every (evader, pursuer) pair of that seed's quick runs (``runs/exploit/drone20d-
<method>-s<seed>``, trained by ``benchmarks/exploitability.py``) from the same starts, 1 s at dt 0.02 s.

Records in ``benchmarks/results/matchup_drones_near.json``, one per (seed, evader, pursuer): ``captures``
(downwash), ``exits`` (the evader left the arena first), ``nonfinite``, ``n``, ``capture_rate``, the starts'
value and the command. ``table`` prints downwash captures and exits in percent, mean +- standard error over
seeds per cell, and each pursuer's column mean over the learned evaders with its standard error over seeds.

    .venv/bin/python benchmarks/matchup_drones_near.py run --seeds 0 1 2
    .venv/bin/python benchmarks/matchup_drones_near.py table
"""
from __future__ import annotations

import json

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.harness import MADR, REPO, provenance, se_mean, sh, store, subcommands  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "matchup_drones_near.json"
OUT = REPO / "benchmarks" / "matchup_drones_near"
IDENTITY = ("system", "seed", "evader", "pursuer", "n", "starts_method", "duration", "dt")


def run_dir(method: str, seed: int):
    return REPO / "runs" / "exploit" / f"drone20d-{method}-s{seed}"


def run(args) -> None:
    methods = args.methods.split(",")
    for seed in args.seeds:
        runs = [str(run_dir(m, seed)) for m in methods]
        missing = [r for r, m in zip(runs, methods) if not (run_dir(m, seed) / "summary.json").exists()]
        if missing:
            raise SystemExit(f"missing finished runs {missing}: run benchmarks/exploitability.py --system drone20d "
                             f"--seeds {seed} first")
        out = OUT / (f"s{seed}" if args.duration == 1.0 else f"s{seed}-{args.duration:g}s")
        cmd = [MADR, "matchup", "drone20d", "--evaders", ",".join(methods), "--pursuers",
               ",".join(methods + args.extra_pursuers.split(",")), "--runs", *runs, "--initial", "near",
               "--initial-value", str(run_dir(args.starts_method, seed)), "--n", str(args.n), "--duration",
               str(args.duration), "--dt", str(args.dt), "--seed", str(seed), "--out", str(out), "--no-progress"]
        res = sh(cmd)
        print(res.stdout.strip(), flush=True)
        played = json.loads((out / "matchups.json").read_text())
        for e, row in played["captures"].items():
            for p, captures in row.items():
                rec = {"system": "drone20d", "seed": seed, "evader": e, "pursuer": p, "n": played["n"],
                       "starts_method": args.starts_method, "duration": played["duration"], "dt": played["dt"],
                       "captures": captures, "exits": played["exits"][e][p], "nonfinite": played["nonfinite"][e][p],
                       "capture_rate": played["capture_rate"][e][p], "command": " ".join(cmd),
                       **provenance()}
                store(RESULTS, rec, IDENTITY)
    table(args)


def table(_args=None) -> None:
    records = json.loads(RESULTS.read_text()) if RESULTS.exists() else []
    if not records:
        print("no records")
        return
    for duration in sorted({r["duration"] for r in records}):
        game_table([r for r in records if r["duration"] == duration])
        print()


def game_table(records: list[dict]) -> None:
    """One game length: downwash captures (exits) per cell, and each pursuer over the learned evaders."""
    cells: dict = {}
    for r in records:
        cells.setdefault((r["evader"], r["pursuer"]), []).append(r)
    evaders = sorted({e for e, _ in cells})
    pursuers = sorted({p for _, p in cells})
    pct = lambda rs, key: np.array([100.0 * r[key] / r["n"] for r in rs])
    seeds = sorted({r["seed"] for r in records})
    n = sorted({r["n"] for r in records})
    print(f"{records[0]['duration']:g} s game, dt {records[0]['dt']:g} s: downwash captures % (exits %), mean +- SE "
          f"over seeds {seeds}, n = {n} near starts per seed (by the {records[0]['starts_method']} value)\n")
    print("| evader \\ pursuer | " + " | ".join(pursuers) + " |")
    print("|---|" + "---:|" * len(pursuers))
    for e in evaders:
        row = []
        for p in pursuers:
            rs = cells.get((e, p), [])
            c, x = pct(rs, "captures"), pct(rs, "exits")
            row.append(f"{c.mean():.1f} +- {se_mean(c):.1f} ({x.mean():.1f})" if rs else "-")
        print(f"| {e} | " + " | ".join(row) + " |")
    learned = [e for e in evaders if e not in ("zero", "random")]
    print("\n| pursuer | downwash captures % over the learned evaders (mean +- SE over seeds) | exits % |")
    print("|---|---:|---:|")
    for p in pursuers:
        per_seed_c, per_seed_x = [], []
        for s in seeds:
            rs = [r for r in records if r["pursuer"] == p and r["seed"] == s and r["evader"] in learned]
            if rs:
                per_seed_c.append(np.mean(pct(rs, "captures")))
                per_seed_x.append(np.mean(pct(rs, "exits")))
        c, x = np.array(per_seed_c), np.array(per_seed_x)
        print(f"| {p} | {c.mean():.2f} +- {se_mean(c):.2f} | {x.mean():.2f} +- {se_mean(x):.2f} |")


def _run_arguments(p) -> None:
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--methods", default="madr,vanilla,isaacs")
    p.add_argument("--extra-pursuers", default="zero", help="pursuer floors beside the learned ones")
    p.add_argument("--starts-method", default="madr", help="whose value picks the near starts (the least "
                   "exploitable method in benchmarks/results/exploitability.json)")
    p.add_argument("--n", type=int, default=300)
    p.add_argument("--duration", type=float, default=1.0)
    p.add_argument("--dt", type=float, default=0.02)


def main() -> None:
    subcommands(__doc__.splitlines()[0], {"run": (run, _run_arguments), "table": (table, None)})


if __name__ == "__main__":
    main()
