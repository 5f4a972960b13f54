"""Sensitivity of the lookahead evader's capture rate to its hold, on frontier runs.

    .venv/bin/python benchmarks/lookahead_hold.py [--budget medium] [--variants madr-focus-lfeat,vanilla-band-lfeat]
        [--seeds 0,1,2] [--holds 0.1,0.2,0.4]

For each run ``runs/frontier/<budget>/<variant>_seed<seed>`` (trained by ``benchmarks/frontier.py``):
the capture rate (%) of ``policies.value_lookahead_player(run, "evader", hold)`` against the DP pursuer on
the frontier's protocol (``Evaluator.capture_vs_dp``: 100 near states, 3 s, dt 0.05 s). Prints mean ± sample
standard deviation over seeds per (variant, hold). The frontier table uses ``policies.LOOKAHEAD_HOLD``.
"""
from __future__ import annotations

import argparse

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.frontier import Evaluator  # noqa: E402
from benchmarks.harness import REPO, fmt, mean_std  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", default="medium")
    ap.add_argument("--variants", default="madr-focus-lfeat,vanilla-band-lfeat")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--holds", default="0.1,0.2,0.4")
    args = ap.parse_args()
    from madr.policies import value_lookahead_player
    from madr.training import load_value

    ev = Evaluator()
    seeds = [int(s) for s in args.seeds.split(",")]
    print("| variant | hold s | per seed (%) | mean ± std (%) |\n|---|---:|---|---:|")
    for variant in args.variants.split(","):
        runs = [load_value(REPO / "runs" / "frontier" / args.budget / f"{variant}_seed{s}") for s in seeds]
        for hold in (float(h) for h in args.holds.split(",")):
            rates = [ev.capture_vs_dp(value_lookahead_player(tv, "evader", hold)) for tv in runs]
            print(f"| {variant} | {hold:g} | {', '.join(f'{r:.0f}' for r in rates)} | "
                  f"{fmt(*mean_std(np.asarray(rates)), 1)} |", flush=True)


if __name__ == "__main__":
    main()
