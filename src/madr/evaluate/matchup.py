"""Capture-rate and time-to-capture matchup tables (spec section 4).

Every (evader, pursuer) pair plays the same initial states. A run counts as
captured if l <= 0 at any step (capture or, for Dubins, the evader leaving
the arena; both counts are kept). Capture rate in percent; mean time to
capture over the captured runs (seconds).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from madr.grid import GridSolution, lifted_value
from madr.simulate import simulate
from madr.systems.base import System


def dubins_initial_states(system, grid: GridSolution, n: int = 100, seed: int = 0, band=(0.0, 0.1),
                          max_tries: int = 200) -> np.ndarray:
    """States with band[0] < V_DP < band[1]: evader uniform in the arena (uniform heading), pursuer at a
    relative pose drawn uniformly over the grid's relative domain, rejected if outside the arena."""
    rng = np.random.default_rng(seed)
    (lo, hi) = system.arena
    rel_lo = np.array([grid.axes[0][0], grid.axes[1][0]])
    rel_hi = np.array([grid.axes[0][-1], grid.axes[1][-1]])
    found = []
    for _ in range(max_tries):
        m = 20 * n
        e = np.column_stack([rng.uniform(lo[0], hi[0], m), rng.uniform(lo[1], hi[1], m), rng.uniform(-np.pi, np.pi, m)])
        r = np.column_stack([rng.uniform(rel_lo[0], rel_hi[0], m), rng.uniform(rel_lo[1], rel_hi[1], m),
                             rng.uniform(-np.pi, np.pi, m)])
        c, s = np.cos(e[:, 2]), np.sin(e[:, 2])
        p = np.column_stack([e[:, 0] + c * r[:, 0] - s * r[:, 1], e[:, 1] + s * r[:, 0] + c * r[:, 1],
                             np.mod(e[:, 2] + r[:, 2] + np.pi, 2 * np.pi) - np.pi])
        x = np.concatenate([e, p], axis=1).astype(np.float32)
        inside = np.all((p[:, :2] >= lo) & (p[:, :2] <= hi), axis=1)
        v = np.asarray(lifted_value(grid, x))
        ok = inside & (v > band[0]) & (v < band[1]) & (np.asarray(system.batch_boundary(jnp.asarray(x))) > 0)
        found.extend(x[ok])
        if len(found) >= n:
            return np.asarray(found[:n])
    raise RuntimeError(f"found only {len(found)} of {n} initial states with V_DP in {band}")


def far_initial_states(system, n: int = 5, seed: int = 0, min_distance: float = 3.0) -> np.ndarray:
    """Both cars uniform in the arena with uniform headings, at least ``min_distance`` apart."""
    rng = np.random.default_rng(seed)
    (lo, hi) = system.arena
    found = []
    while len(found) < n:
        e = np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]
        p = np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]
        if np.linalg.norm(e[:2] - p[:2]) >= min_distance:
            found.append(np.r_[e, p])
    return np.asarray(found, np.float32)


def random_initial_states(system, n: int = 100, seed: int = 0, max_rounds: int = 100) -> np.ndarray:
    """Uniform states of the sampling box with both players inside the arena and not captured (l > 0)."""
    lo, hi = system.arena
    found, total = [], 0
    for r in range(max_rounds):
        x = system.sample_states(jax.random.fold_in(jax.random.PRNGKey(seed), r), 20 * n)
        xe, xp = jax.vmap(system.split)(x)
        pe = np.asarray(jax.vmap(system.evader.position)(xe))
        pp = np.asarray(jax.vmap(system.pursuer.position)(xp))
        inside = np.all((pe >= lo) & (pe <= hi) & (pp >= lo) & (pp <= hi), axis=1)
        ok = inside & (np.asarray(system.batch_boundary(x)) > 0)
        found.append(np.asarray(x)[ok])
        total += ok.sum()
        if total >= n:
            return np.concatenate(found)[:n]
    raise RuntimeError(f"found only {total} of {n} initial states inside the arena")


def play_matchups(system: System, evaders: dict, pursuers: dict, x0, duration: float, dt: float = 0.05,
                  progress: bool = True) -> dict:
    """Capture rate (%), mean time to capture (s), capture and exit counts for every pairing."""
    from tqdm.auto import tqdm

    out = {"capture_rate": {}, "time_to_capture": {}, "captures": {}, "exits": {}, "n": int(len(x0)),
           "duration": duration, "dt": dt}
    pairs = [(e, p) for e in evaders for p in pursuers]
    bar = tqdm(pairs, disable=not progress, desc="matchups", unit="pair")
    results = {}
    for e, p in bar:
        bar.set_postfix(evader=e, pursuer=p)
        res = simulate(system, evaders[e], pursuers[p], x0, duration, dt, record=True)
        results[(e, p)] = res
        failed = np.isfinite(res.failure_time)
        out["capture_rate"].setdefault(e, {})[p] = float(100.0 * failed.mean())
        out["time_to_capture"].setdefault(e, {})[p] = float(res.failure_time[failed].mean()) if failed.any() else None
        out["captures"].setdefault(e, {})[p] = int(np.isfinite(res.capture_time).sum())
        out["exits"].setdefault(e, {})[p] = int((np.isfinite(res.exit_time) & ~np.isfinite(res.capture_time)).sum())
    return out, results


def table_markdown(table: dict, key: str, fmt: str) -> str:
    rows = list(table[key])
    cols = list(next(iter(table[key].values())))
    lines = ["| evader \\ pursuer | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for r in rows:
        cells = ["-" if table[key][r][c] is None else format(table[key][r][c], fmt) for c in cols]
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_tables(table: dict, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, fmt in (("capture_rate", ".0f"), ("time_to_capture", ".2f")):
        cols = list(next(iter(table[key].values())))
        p = out_dir / f"{key}.csv"
        with open(p, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["evader"] + cols)
            for r, row in table[key].items():
                w.writerow([r] + ["" if row[c] is None else row[c] for c in cols])
        paths.append(p)
        md = out_dir / f"{key}.md"
        md.write_text(table_markdown(table, key, fmt) + "\n")
        paths.append(md)
    j = out_dir / "matchups.json"
    j.write_text(json.dumps(table, indent=2) + "\n")
    paths.append(j)
    return paths
