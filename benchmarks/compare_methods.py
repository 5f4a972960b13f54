"""Vanilla vs MPC-guided vs MADR on Dubins at one budget: unsafe volume and IOU against the grid.

    .venv/bin/madr grid dubins6d --grid 101 --out runs/grid_dubins_101.npz
    .venv/bin/python benchmarks/compare_methods.py --grid runs/grid_dubins_101.npz [--preset quick] [--seed 0]

Trains each method with the same preset, steps, network and seed
(``runs/compare/<method>``; an existing finished run is reused), then prints
the paper's Table II columns for each: unsafe volume on the slice and the
safe-set IOU, plus the unsafe-set IOU, false-safe fraction, wall time and the
share of it spent generating MPC data.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", required=True)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="vanilla,mpc,madr")
    ap.add_argument("--out", default="runs/compare")
    ap.add_argument("--steps", type=int)
    args = ap.parse_args()
    madr = [sys.executable, "-m", "madr.cli"]
    rows = []
    for method in args.methods.split(","):
        run = Path(args.out) / f"{method}_seed{args.seed}"
        if not (run / "summary.json").exists():
            cmd = madr + ["train", "dubins6d", "--method", method, "--preset", args.preset, "--seed", str(args.seed),
                          "--out", str(run), "--no-progress"]
            if args.steps:
                cmd += ["--steps", str(args.steps)]
            if (run / "config.yaml").exists():
                cmd.append("--resume")
            subprocess.run(cmd, check=True)
        summary = json.loads((run / "summary.json").read_text())
        m = json.loads(subprocess.run(madr + ["evaluate", "brt", str(run), "--grid", args.grid, "--json"],
                                      check=True, capture_output=True, text=True).stdout)
        rows.append((method, m, summary))
    grid_vol = rows[0][1]["grid_unsafe_volume"]
    print(f"# dubins6d, preset {args.preset}, seed {args.seed}; slice {rows[0][1]['resolution']} at tau = "
          f"{rows[0][1]['tau']:g} s; grid {args.grid}")
    print("| method | unsafe volume | IOU (safe) | IOU (unsafe) | false safe | false unsafe | wall s | MPC data share |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| DP (grid) | {100 * grid_vol:.2f}% | 1 | 1 | 0 | 0 | - | - |")
    for method, m, s in rows:
        share = s.get("mpc_generation_s", 0.0) / s["wall_s"] if s["wall_s"] else 0.0
        print(f"| {method} | {100 * m['learned_unsafe_volume']:.2f}% | {m['iou']:.4f} | {m['iou_unsafe']:.4f} | "
              f"{100 * m['false_safe']:.2f}% | {100 * m['false_unsafe']:.2f}% | {s['wall_s']:.0f} | {100 * share:.0f}% |")


if __name__ == "__main__":
    main()
