"""Safety-filter evaluation: a nominal task controller with and without each filter, against adversaries.

Every (controller, adversary) pair plays the same start states for the
task's duration (RK4, zero-order hold at the task's ``dt``). Per pair:
``safety_rate`` = share of runs with ``l > 0`` at every step; ``task_success``
= share that reached the goal and stayed safe for the whole game;
``intervention_share`` = mean over runs of the share of steps (until the end
or the first failure) at which the filter changed the nominal input;
``left_domain`` = share of runs whose state left the value's domain (the
sampling box, ``System.in_domain``) before their end, where a learned value
is extrapolation; ``failed_outside`` = share of runs that failed after
leaving it; ``nonfinite`` = share of runs whose state went non-finite (each
also counted as a failure). The *strongest* adversary is the one giving the
unfiltered value controller its lowest safety rate (ties: lowest mean over all controllers).

``evaluate_run`` plays them for a run and writes ``filter.json``, ``filter.md`` and ``filter_games.png``;
its errors are ``ValueError``s whose message starts with the parameter at fault.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from madr import filters as F
from madr import policies as P
from madr.evaluate.players import run_pursuer
from madr.files import atomic_write_text, json_text, write_json
from madr.learned import require_learned_value
from madr.simulate import simulate
from madr.tables import markdown_table
from madr.tasks import Task

CONTROLLERS = ("nominal", "least-restrictive", "minimal-change", "value")
TRUST = ("everywhere", "box")
FALLBACKS = ("gradient", "lookahead", "online-mpc")


def fallback_player(trained, name: str, mpc_samples: int = 50, mpc_iterations: int = 5, mpc_horizon_steps: int = 10,
                    mpc_dt: float | None = None, mpc_seed: int = 0):
    """Player I when a filter intervenes and the unfiltered value controller, by name, at the full horizon
    (stationary): ``gradient`` (the value's u*), ``lookahead`` (one-step minimax on V), ``online-mpc``."""
    if name == "gradient":
        return P.value_player(trained, "evader")
    if name == "lookahead":
        return P.value_lookahead_player(trained, "evader")
    if name == "online-mpc":
        return P.mpc_player(trained, "evader", samples=mpc_samples, iterations=mpc_iterations,
                            horizon_steps=mpc_horizon_steps,
                            dt=float(trained.config.mpc.dt if mpc_dt is None else mpc_dt), seed=mpc_seed + 1)
    raise ValueError(f"fallback must be one of {', '.join(FALLBACKS)}; got {name!r}")


def adversary_players(trained, names, mpc_samples: int = 50, mpc_iterations: int = 5, mpc_horizon_steps: int = 10,
                      mpc_dt: float | None = None, seed: int = 0) -> dict:
    """Player II policies by name: ``value`` (the value's d* at the full horizon), ``mpc`` (online adversarial
    sampling-based MPC), ``zero``, or a run directory (its player II)."""
    from pathlib import Path

    out = {}
    mpc_dt = float(trained.config.mpc.dt if mpc_dt is None else mpc_dt)
    for name in names:
        if name == "value":
            out[name] = P.value_player(trained, "pursuer")
        elif name == "mpc":
            out[name] = P.mpc_player(trained, "pursuer", samples=mpc_samples, iterations=mpc_iterations,
                                     horizon_steps=mpc_horizon_steps, dt=mpc_dt, seed=seed)
        elif name == "zero":
            out[name] = P.constant_player(trained.system, "pursuer")
        elif Path(name).exists():
            out[name] = run_pursuer(trained, name)[0]
        else:
            raise ValueError(f"adversary must be value, mpc, zero or a run directory; got {name!r}")
    return out


def controllers(trained, task: Task, threshold: float = 0.0, rate: float = 1.0, lookahead: float = 0.0,
                trust: str = "everywhere", fallback: str = "gradient", **fallback_options) -> dict:
    """The four players I. ``trust``: ``everywhere``, or ``box``, where the filters play u* wherever the state
    is outside the value's domain (``System.in_domain``). ``fallback`` (``fallback_player``): what the
    least-restrictive filter plays where it intervenes, and the ``value`` row's controller."""
    if trust not in TRUST:
        raise ValueError(f"trust must be one of {', '.join(TRUST)}; got {trust!r}")
    value = F.value_of_run(trained)
    s = trained.system
    domain = s.in_domain if trust == "box" else None
    safe = fallback_player(trained, fallback, **fallback_options)
    return {"nominal": task.nominal,
            "least-restrictive": F.least_restrictive(s, value, task.nominal, threshold, lookahead=lookahead,
                                                     domain=domain,
                                                     fallback=None if fallback == "gradient" else safe,
                                                     fallback_name=fallback),
            "minimal-change": F.minimal_change(s, value, task.nominal, rate, threshold, domain=domain),
            "value": safe}


def last_steps(failure_time: np.ndarray, dt: float, steps: int) -> np.ndarray:
    """(B,) int: each run's last step, the failure step ``round(failure_time / dt)`` or ``steps`` if it never
    failed (``simulate`` plays ``steps = round(duration / dt)``)."""
    failed = np.isfinite(failure_time)
    return np.where(failed, np.minimum(np.round(np.where(failed, failure_time, 0.0) / dt), steps), steps).astype(int)


def left_domain(system, xs: np.ndarray, failure_time: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Whether each recorded run ``xs`` (steps + 1, B, n) left ``system``'s domain (the sampling box) at or
    before its ``last_steps`` step, (B,) bool, and when it first did, (B,) seconds (inf if never)."""
    steps = xs.shape[0] - 1
    outside = ~np.asarray(system.in_domain(xs))
    first_out = np.where(outside.any(0), outside.argmax(0), steps + 1)
    return first_out <= last_steps(failure_time, dt, steps), np.where(first_out <= steps, first_out * dt, np.inf)


def intervention_flags(flt: F.SafetyFilter, xs: np.ndarray, dt: float) -> np.ndarray:
    """(steps, B) bool: where ``flt`` changed the nominal input along recorded states ``xs`` (steps + 1, B, n)."""
    steps = xs.shape[0] - 1
    fn = jax.jit(jax.vmap(lambda x, t: flt.decide(x, t)[1]))
    return np.asarray(fn(jnp.asarray(xs[:-1]), jnp.arange(steps) * dt))


def evaluate_filters(trained, task: Task, adversaries: dict, n: int = 100, seed: int = 0, threshold: float = 0.0,
                     rate: float = 1.0, duration: float | None = None, dt: float | None = None,
                     progress: bool = True, lookahead: float = 0.0, trust: str = "everywhere",
                     fallback: str = "gradient", **fallback_options) -> tuple[dict, dict]:
    """Table (nested dicts keyed adversary -> controller -> metric) and the recorded games. ``lookahead``
    (s): the least-restrictive filter's check of the held step (pass the game's dt for a sampled loop);
    ``trust``: where the filters believe the value (``controllers``)."""
    from tqdm.auto import tqdm

    duration = float(task.duration if duration is None else duration)
    dt = float(task.dt if dt is None else dt)
    x0 = task.start_states(n, seed)
    ctrls = controllers(trained, task, threshold, rate, lookahead, trust, fallback, **fallback_options)
    pairs = [(a, c) for a in adversaries for c in ctrls]
    table, games = {a: {} for a in adversaries}, {}
    bar = tqdm(pairs, disable=not progress, desc="filter games", unit="pair")
    for a, c in bar:
        bar.set_postfix(adversary=a, controller=c)
        t0 = time.perf_counter()
        res = simulate(trained.system, ctrls[c], adversaries[a], x0, duration, dt, record=True)
        safe = np.isinf(res.failure_time)
        reached = task.reached(res.xs).any(axis=0)
        left, exit_t = left_domain(trained.system, res.xs, res.failure_time, dt)
        row = {"safety_rate": float(safe.mean()), "task_success": float((safe & reached).mean()),
               "reached_goal": float(reached.mean()), "left_domain": float(left.mean()),
               "failed_outside": float((left & ~safe).mean()),
               "nonfinite": float(np.isfinite(res.nonfinite_time).mean()),
               "median_exit_s": float(np.median(exit_t[left])) if left.any() else None,
               "wall_s": time.perf_counter() - t0}
        flags = None
        if isinstance(ctrls[c], F.SafetyFilter):
            flags = intervention_flags(ctrls[c], res.xs, dt)
            steps = flags.shape[0]
            end = last_steps(res.failure_time, dt, steps)
            live = np.arange(steps)[:, None] < np.maximum(end, 1)[None]
            row["intervention_share"] = float(np.mean((flags & live).sum(0) / live.sum(0)))
        table[a][c] = row
        games[(a, c)] = (res, flags)
    strongest = min(adversaries, key=lambda a: (table[a]["value"]["safety_rate"],
                                                np.mean([r["safety_rate"] for r in table[a].values()])))
    meta = {"n": n, "seed": seed, "duration": duration, "dt": dt, "threshold": threshold, "rate": rate,
            "lookahead": lookahead, "trust": trust, "fallback": fallback,
            "task": task.name, "task_description": task.description, "strongest_adversary": strongest,
            "filters": {c: ctrls[c].description for c in ctrls if isinstance(ctrls[c], F.SafetyFilter)}}
    return {"meta": meta, "table": table}, games


def table_markdown(result: dict) -> str:
    pct = lambda v: f"{100 * v:.1f}%"
    rows = [(a, c, pct(r["safety_rate"]), pct(r["task_success"]), pct(r["reached_goal"]),
             pct(r["intervention_share"]) if "intervention_share" in r else "-", pct(r["left_domain"]),
             pct(r["failed_outside"]))
            for a, by_controller in result["table"].items() for c, r in by_controller.items()]
    return markdown_table(("adversary", "controller", "safety rate", "task success", "reached goal",
                           "intervention share", "left domain", "failed outside"), rows, "llrrrrrr")


@dataclass(frozen=True)
class FilterResult:
    """What ``evaluate_run`` wrote: ``record`` (filter.json: ``meta`` and ``table``) in ``out``; ``system`` is
    the game's name."""

    out: Path
    system: str
    record: dict = field(repr=False)

    def to_json(self) -> str:
        return json_text(self.record)

    def to_markdown(self) -> str:
        """The games played, each filter, the table and where the files are."""
        meta = self.record["meta"]
        strongest = meta["strongest_adversary"]
        return "\n".join([f"{self.system}: {meta['task_description']}; {meta['n']} games of {meta['duration']:g} s, "
                          f"dt {meta['dt']:g} s; strongest adversary: {strongest}",
                          *(f"  {c}: {d}" for c, d in meta["filters"].items()), table_markdown(self.record),
                          f"trajectories (vs {strongest}) {meta['figure']}; table {self.out / 'filter.md'}"])


def check_settings(lookahead: float | None = 0.0, trust: str = "everywhere", fallback: str = "gradient") -> None:
    """Refuse (``ValueError``) filter settings that name nothing; nothing needs to be loaded for this."""
    if lookahead is not None and not 0 <= lookahead < math.inf:
        raise ValueError(f"lookahead must be None (the game's dt) or seconds >= 0, got {lookahead}")
    if trust not in TRUST:
        raise ValueError(f"trust must be one of {', '.join(TRUST)}, got {trust!r}")
    if fallback not in FALLBACKS:
        raise ValueError(f"fallback must be one of {', '.join(FALLBACKS)}, got {fallback!r}")


def evaluate_run(trained, out: Path, *, adversaries=("value", "mpc"), n: int = 100, seed: int = 0,
                 threshold: float = 0.0, rate: float = 1.0, duration: float | None = None, dt: float | None = None,
                 lookahead: float | None = 0.0, trust: str = "everywhere", fallback: str = "gradient",
                 mpc_samples: int = 50, mpc_iterations: int = 5, mpc_horizon: int = 10, mpc_dt: float | None = None,
                 progress: bool = True, warn: Callable[[str], None] | None = None) -> FilterResult:
    """``evaluate_filters`` for ``trained``'s system task (``tasks.task_for``) against the player II named in
    ``adversaries`` (``adversary_players``); write ``out/filter.json`` and ``out/filter.md``, then
    ``out/filter_games.png`` (the games against the strongest adversary). ``lookahead`` None: the game's
    ``dt``. ``warn``: told when the figure cannot be written."""
    from madr.evaluate.figures import try_figure
    from madr.plots import plot_filter_games
    from madr.tasks import task_for

    check_settings(lookahead, trust, fallback)
    require_learned_value(trained, "trained must be a learned value")
    task = task_for(trained.system)
    lookahead = float(task.dt if dt is None else dt) if lookahead is None else lookahead
    advs = adversary_players(trained, list(adversaries), mpc_samples, mpc_iterations, mpc_horizon, mpc_dt, seed)
    result, games = evaluate_filters(trained, task, advs, n=n, seed=seed, threshold=threshold, rate=rate,
                                     duration=duration, dt=dt, progress=progress, lookahead=lookahead, trust=trust,
                                     fallback=fallback, mpc_samples=mpc_samples, mpc_iterations=mpc_iterations,
                                     mpc_horizon_steps=mpc_horizon, mpc_dt=mpc_dt, mpc_seed=seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result["meta"]["figure"] = str(out / "filter_games.png")
    write_json(out / "filter.json", result)
    atomic_write_text(out / "filter.md", table_markdown(result) + "\n")
    if try_figure(plot_filter_games, games, task, result["meta"]["strongest_adversary"], out / "filter_games.png",
                  warn=warn) is None:
        result["meta"]["figure"] = None
        write_json(out / "filter.json", result)
    return FilterResult(out, trained.system.name, result)
