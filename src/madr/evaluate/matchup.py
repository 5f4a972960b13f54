"""Capture-rate and time-to-capture matchup tables (spec section 4).

Every (evader, pursuer) pair plays the same initial states. A run counts as
captured if l <= 0 at any step (capture or, for Dubins, the evader leaving
the arena; both counts are kept) or if its state goes non-finite (counted
as a capture and kept as ``nonfinite``). Capture rate in percent; mean time to
capture over the captured runs (seconds).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from madr.grid import GridSolution, lifted_value
from madr.systems.dubins import far_initial_states  # noqa: F401 (re-exported)
from madr.systems.game import random_initial_states  # noqa: F401 (re-exported)
from madr.simulate import simulate
from madr.systems.base import System


def initial_states(system: System, protocol: str | None, n: int = 100, seed: int = 0,
                   grid: GridSolution | None = None, value=None) -> tuple[np.ndarray, str]:
    """Start states by one of the protocols the system declares (``initial_state_protocols``; None: its
    first), with the grid's value where the protocol needs one (or ``value``, full states (B, n) -> V(x, T)
    (B,), e.g. a learned value where no grid exists); returns the states and the protocol used."""
    offered = tuple(system.initial_state_protocols)
    if not offered:
        raise ValueError(f"{system.name} declares no matchup initial states (a pursuit-evasion game with an arena "
                         f"offers 'random'; a system can declare initial_state_protocols)")
    protocol = protocol or offered[0]
    if protocol not in offered:
        raise ValueError(f"protocol must be one of {', '.join(offered)} for {system.name}, got {protocol!r}")
    options = None
    if grid is not None:
        if value is None:
            value = lambda x: np.asarray(lifted_value(grid, x, -1, system))
        options = grid.settings.get("reduction", {}).get("options", {})
    return system.initial_states(protocol, n, seed, value=value, reduction_options=options), protocol


PROTOCOL_TEXT = {
    "near": "initial states with 0 < V_DP < 0.1",
    "far": "initial states with the cars >= 3 m apart",
    "random": "random initial states, both players in the arena, not captured",
}


def protocol_text(system: System, protocol: str) -> str:
    """What a protocol's start states are, in words (the system's own ``initial_state_text`` first)."""
    return {**PROTOCOL_TEXT, **getattr(system, "initial_state_text", {})}.get(protocol, f"initial states ({protocol})")


def dubins_initial_states(system, grid: GridSolution, n: int = 100, seed: int = 0) -> np.ndarray:
    """The Dubins protocol (0 < V_DP < 0.1); kept for scripts: ``initial_states(system, "near", ...)``."""
    return initial_states(system, "near", n, seed, grid)[0]


def play_matchups(system: System, evaders: dict, pursuers: dict, x0, duration: float, dt: float = 0.05,
                  progress: bool = True) -> dict:
    """Capture rate (%), mean time to capture (s), capture and exit counts for every pairing."""
    from tqdm.auto import tqdm

    out = {"capture_rate": {}, "time_to_capture": {}, "captures": {}, "exits": {}, "nonfinite": {}, "n": int(len(x0)),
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
        out["nonfinite"].setdefault(e, {})[p] = int(np.isfinite(res.nonfinite_time).sum())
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
    """``capture_rate`` / ``time_to_capture`` as CSV and markdown and the whole table as JSON, each written
    atomically."""
    import io

    from madr.files import atomic_write_text, write_json

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, fmt in (("capture_rate", ".0f"), ("time_to_capture", ".2f")):
        cols = list(next(iter(table[key].values())))
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["evader"] + cols)
        for r, row in table[key].items():
            w.writerow([r] + ["" if row[c] is None else row[c] for c in cols])
        p = out_dir / f"{key}.csv"
        atomic_write_text(p, buf.getvalue())
        paths.append(p)
        md = out_dir / f"{key}.md"
        atomic_write_text(md, table_markdown(table, key, fmt) + "\n")
        paths.append(md)
    paths.append(write_json(out_dir / "matchups.json", table))
    return paths


def write_starts(x0, protocol: str, out_dir: Path) -> Path:
    """``initial_states.npz`` in ``out_dir``: the start states every pairing played (``x0``, (n, state_dim)) and
    the protocol in words, so a table can be re-played or checked; atomically."""
    import io

    from madr.files import atomic_write

    buf = io.BytesIO()
    np.savez(buf, x0=np.asarray(x0, np.float32), protocol=np.asarray(protocol))
    path = Path(out_dir) / "initial_states.npz"
    atomic_write(path, lambda fh: fh.write(buf.getvalue()))
    return path
