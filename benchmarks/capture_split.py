"""Captures against arena exits in ``capture_vs_dp`` (`benchmarks/frontier.py`'s protocol).

    .venv/bin/python benchmarks/capture_split.py runs/frontier/quick/madr-focus_seed0 ...

For the grid's own evaders (``dp``: the wall-free relative value; ``dp-walls``: the gradient of
min(V_DP, wall distance)) and each run's evader (its value's gradient at tau = T) against the DP pursuer
from the 100 near states: the capture rate (%), the real captures and the arena exits without capture.
"""
from __future__ import annotations

import sys

import numpy as np

if not __package__:  # run as a file: make the `benchmarks` package importable
    import _bootstrap
    _bootstrap.repo_on_path()
from benchmarks.frontier import Evaluator  # noqa: E402

from madr.policies import value_player  # noqa: E402
from madr.simulate import simulate  # noqa: E402
from madr.training import load_value  # noqa: E402


def main() -> None:
    ev = Evaluator()
    grid_evaders = ev.grid_evaders()
    players = {name: grid_evaders[name] for name in ("dp", "dp-walls")}
    players.update({run: value_player(load_value(run), "evader") for run in sys.argv[1:]})
    print("| evader | capture rate % | captures | arena exits (not captured) |")
    print("|---|---:|---:|---:|")
    for name, evader in players.items():
        res = simulate(ev.system, evader, ev.dp_pursuer, ev.x0, ev.system.horizon, 0.05, record=False)
        captured = np.isfinite(res.capture_time)
        exits = np.isfinite(res.exit_time) & ~captured
        print(f"| {name} | {100 * np.isfinite(res.failure_time).mean():.0f} | {captured.sum()} | {exits.sum()} |")


if __name__ == "__main__":
    main()
