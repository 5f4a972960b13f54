"""Safe rate and cost error of a learned value (spec section 2's metric).

From states the value calls safe (``V(x, T) > 0``, uniform in the sampling
box), roll out for the horizon T with the value's optimal control against
the value's worst-case disturbance (both from ``grad_x V`` at the remaining
time-to-go ``T - t``), RK4 at a fine ``dt``. Rollouts run in chunks of
``chunk`` states; each chunk compiles the game once, so the default plays
100,000 rollouts in one compiled call. ``claimed_safe_fraction`` = share of
the sampling box with ``V > 0`` (a conservative value scores a high safe
rate on a small set: read the two together). ``safe_rate`` = share whose
``min_t l(x(t)) > 0``; the cost error is ``min_t l - V(x0, T)``: negative
means the value overestimated safety. Subsets a system declares
(``evaluation_subsets``, e.g. the quadrotor's high-speed states) get their
own ``<name>_n`` and ``<name>_safe_rate``. For another objective than avoid
(``madr.objectives``) the rollout's payoff replaces ``min_t l``: ``success_rate``
(also written as ``safe_rate``) is the share whose payoff is positive (for
reach-avoid: the target entered with ``l > 0`` up to then), from states with
``V > 0`` (those the value calls winnable). With a grid the starts are the
states both the value and the grid call winnable (``starts``), so that a
value's overreach is not charged to its closed loop, and ``inside_margins`` gives the rate again from the
starts at least ``margin`` inside the grid's set (``V_grid > margin``): failures at the set's edge, where a
grid's own interpolation error lives, are told apart from failures deep inside. A rollout that goes non-finite
is unsafe (``madr.rollout.rollout_payoff``) and counted in ``nonfinite``; the cost error figures
are over the finite rollouts. With a target (reach, reach-avoid) the finite rollouts that failed are split in
two shares of the starts: ``failed_failure_set_first`` (reach-avoid only: ``l <= 0`` at or before the first
step inside the target, or at any step if it was never entered; ``madr.rollout.rollout_outcome``) and
``failed_target_not_reached`` (the target never entered, the failure set never touched); with ``nonfinite / n``
they add up to ``1 - success_rate``. ``left_domain`` is the share of rollouts whose state left the sampling box (the
domain the value was trained on; an angle is never outside) at some step while outside the failure set: there the
players act on an extrapolated gradient. ``success_rate_in_domain`` is the success rate of the others (None if none).
All come from one compiled pass per chunk (``madr.rollout.rollout_outcome``).

``evaluate_run`` scores a run and writes ``safety.json`` and the histogram ``cost_error.png``. ``safety_metrics`` also
returns, under a private key that ``evaluate_run`` does not write, the finite cost errors (``_errors``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from madr import policies as P
from madr.batching import map_chunks, rejection_sample
from madr.files import json_text, write_json
from madr.tables import markdown_table


def positive_states(system, value: Callable, n: int, seed: int = 0, batch: int = 50_000, max_rounds: int = 200,
                    what: str = "states with V > 0"):
    """``n`` states uniform in the system's sampling box (projected onto its manifold) with ``value(xs) > 0``,
    where ``value`` maps a batch (b, state_dim) to (b,) (called as given: jit it yourself). Round ``r`` draws
    ``batch`` states from ``fold_in(PRNGKey(seed), r)``. Returns the states, their values and the share of all
    drawn states that were accepted (an unbiased estimate of the box's share with value > 0); a NaN value is
    never accepted. Raises ``RuntimeError`` naming ``what`` after ``max_rounds`` rounds."""

    def draw(r):  # states with their values as a last column, so each value is computed once
        xs = system.sample_states(jax.random.fold_in(jax.random.PRNGKey(seed), r), batch)
        return np.column_stack([np.asarray(xs), np.asarray(value(xs))])

    rows, share = rejection_sample(draw, lambda rows: rows[:, -1] > 0, n, max_rounds, what)
    return rows[:, :-1], rows[:, -1], share


def safe_states(trained, n: int, seed: int = 0, batch: int = 50_000, max_rounds: int = 200, grid=None):
    """n states with V(x, T) > 0 (uniform in the sampling box), their values, and the share of sampled states
    with V > 0 (the fraction of the box the value calls safe). With ``grid`` (a ``GridSolution`` of the same
    game, storing tau = T) the states are those both call safe (``V > 0`` and ``V_grid > 0``), and the share
    is of that joint set."""
    from madr.grid import lifted_value

    system = trained.system
    T = system.horizon
    value = jax.jit(lambda xs: trained.value(xs, jnp.full(xs.shape[0], T)))
    k = None if grid is None else grid.tau_index(T)

    def joint(xs):  # a state the grid calls lost gets a non-positive value
        v = np.asarray(value(xs))
        if grid is not None:
            v = np.where(np.asarray(lifted_value(grid, xs, k, system)) > 0, v, -np.inf)
        return v

    what = "states with V > 0" + ("" if grid is None else " and V_grid > 0")
    return positive_states(system, joint, n, seed, batch, max_rounds, what)


def safety_metrics(trained, n: int = 100_000, seed: int = 0, dt: float = 0.005, chunk: int = 100_000,
                   disturbance: str = "value", grid=None) -> dict:
    system = trained.system
    T = system.horizon
    if grid is not None:
        from madr.evaluate.brt import check_grid_matches

        check_grid_matches(system, grid, trained.config.objective)
    x0, v0, claimed = safe_states(trained, n, seed, grid=grid)
    u_pol = P.value_player(trained, "evader", "remaining", T)
    if disturbance == "value":
        d_pol = P.value_player(trained, "pursuer", "remaining", T)
    elif disturbance == "mpc":
        d_pol = P.mpc_player(trained, "pursuer", dt=dt)
    else:
        raise ValueError(f"disturbance must be value or mpc; got {disturbance!r}")
    from madr.objectives import get_objective
    from madr.rollout import rollout_outcome

    objective = trained.config.objective
    obj = get_objective(objective)
    with_target = obj.needs_target
    # The payoff (min_t l for avoid), whether the failure set was touched before the target was entered, and
    # whether the state left the sampling box (the value's domain) outside the failure set, in one pass.
    run = rollout_outcome(system, u_pol, d_pol, T, dt, objective)
    columns = lambda part: np.column_stack([np.asarray(a, np.float64) for a in run(jnp.asarray(part, jnp.float32))])
    min_l, first, left = map_chunks(columns, x0, chunk, jit=False).T
    min_l, first, left = min_l.astype(np.float32), first > 0, left > 0  # float32 -> float64 -> float32 is exact
    err = min_l - v0
    finite = np.isfinite(err)
    fin = err[finite] if finite.any() else np.array([np.nan])
    success = float(np.mean(min_l > 0))
    out = {"n": int(n), "dt": dt, "disturbance": disturbance, "objective": objective, "claimed_safe_fraction": claimed,
           "starts": "V > 0" + ("" if grid is None else " and V_grid > 0"),
           "safe_rate": success, "success_rate": success, "nonfinite": int((~finite).sum()),
           "overestimated": float(np.mean(err < 0)), "cost_error_mean": float(fin.mean()),
           "cost_error_p05": float(np.quantile(fin, 0.05)), "cost_error_median": float(np.median(fin))}
    if with_target:  # how the finite rollouts that failed did: the failure set first, or the target never
        failed = finite & ~(min_l > 0)
        if obj.uses_failure:
            out["failed_failure_set_first"] = float(np.mean(failed & first))
        out["failed_target_not_reached"] = float(np.mean(failed & ~first))
    out["left_domain"] = float(np.mean(left))
    out["success_rate_in_domain"] = float(np.mean(min_l[~left] > 0)) if (~left).any() else None
    subsets = {}
    for name, (mask, description) in system.evaluation_subsets(x0).items():
        mask = np.asarray(mask, bool)
        out[f"{name}_n"] = int(mask.sum())
        out[f"{name}_safe_rate"] = float(np.mean(min_l[mask] > 0)) if mask.any() else None
        subsets[name] = description
    if subsets:
        out["subsets"] = subsets
    if grid is not None:  # how deep inside the true set the failures start
        from madr.grid import lifted_value

        v_grid = np.asarray(lifted_value(grid, jnp.asarray(x0), grid.tau_index(T), system))
        out["inside_margins"] = inside_margin_rates(v_grid, min_l > 0)
    out["_errors"] = err[finite]
    return out


# Depths (in units of l) inside the grid's set from which the closed loop's success is also reported.
INSIDE_MARGINS = (0.02, 0.05, 0.1)


def inside_margin_rates(v_grid, ok) -> list[dict]:
    """For each of ``INSIDE_MARGINS``: the share of the starts with ``V_grid > margin`` and the success rate
    (``ok``, (B,) bool) from those starts (None where there are none)."""
    v_grid, ok = np.asarray(v_grid), np.asarray(ok, bool)
    return [{"margin": m, "share": float(np.mean(v_grid > m)),
             "success_rate": float(np.mean(ok[v_grid > m])) if (v_grid > m).any() else None}
            for m in INSIDE_MARGINS]


@dataclass(frozen=True)
class SafetyResult:
    """What ``evaluate_run`` wrote: ``record`` (safety.json) in ``out``; ``title`` names the run and the
    rollouts; ``with_grid``: the starts are those the value and a grid both call safe (winnable)."""

    out: Path
    title: str
    record: dict = field(repr=False)
    with_grid: bool = False

    def to_json(self) -> str:
        return json_text(self.record)

    def to_markdown(self) -> str:
        """The title, the table and where the histogram is."""
        from madr.objectives import get_objective

        m = self.record
        avoid = m["objective"] == "avoid"
        rows = [(f"sampling box {'both call' if self.with_grid else 'the value calls'} "
                 f"{'safe' if avoid else 'winnable'} ({m['starts']})", f"{100 * m['claimed_safe_fraction']:.2f}%"),
                ("safe rate", f"{100 * m['safe_rate']:.2f}%") if avoid else
                (f"success rate ({m['objective']}: {get_objective(m['objective']).event})",
                 f"{100 * m['success_rate']:.2f}%"),
                (f"non-finite rollouts (counted {'unsafe' if avoid else 'failed'})", f"{m['nonfinite']:,}"),
                (f"value overestimated ({'min l' if avoid else 'payoff'} < V)", f"{100 * m['overestimated']:.2f}%"),
                ("cost error mean / median / 5th pct",
                 f"{m['cost_error_mean']:+.3f} / {m['cost_error_median']:+.3f} / {m['cost_error_p05']:+.3f}")]
        if "failed_failure_set_first" in m:
            rows.append(("failed: the failure set touched first (l <= 0 at or before the first step with g < 0)",
                         f"{100 * m['failed_failure_set_first']:.2f}%"))
        if "failed_target_not_reached" in m:
            rows.append(("failed: the target not entered in time" + (", the failure set never touched"
                                                                      if "failed_failure_set_first" in m else ""),
                         f"{100 * m['failed_target_not_reached']:.2f}%"))
        if "left_domain" in m:
            inside = m["success_rate_in_domain"]
            rows += [("left the sampling box (the value's domain) outside the failure set",
                      f"{100 * m['left_domain']:.2f}%"),
                     (f"{'safe' if avoid else 'success'} rate of the rollouts that stayed in it",
                      "-" if inside is None else f"{100 * inside:.2f}%")]
        for name, description in m.get("subsets", {}).items():
            rate = m[f"{name}_safe_rate"]
            rows.append((f"{name.replace('_', '-')} subset ({description}), n = {m[f'{name}_n']}",
                         "-" if rate is None else f"{100 * rate:.2f}%"))
        for d in m.get("inside_margins", []):
            rows.append((f"{'safe' if avoid else 'success'} rate from the starts with V_grid > {d['margin']:g} "
                         f"({100 * d['share']:.1f}% of them)",
                         "-" if d["success_rate"] is None else f"{100 * d['success_rate']:.2f}%"))
        lines = [self.title, markdown_table(("metric", "value"), rows, "lr")]
        return "\n".join(lines + ([f"histogram: {m['histogram']}"] if m["histogram"] is not None else []))


def evaluate_run(trained, out: Path, *, n: int = 100_000, seed: int = 0, dt: float = 0.005,
                 disturbance: str = "value", grid=None, warn: Callable[[str], None] | None = None) -> SafetyResult:
    """``safety_metrics`` of ``trained``; write the histogram ``out/cost_error.png``, then ``out/safety.json``
    (its ``histogram`` None where the figure could not be written; ``warn`` is told why). With ``grid`` every
    error's message starts with ``grid:``."""
    from madr.evaluate.figures import try_figure
    from madr.plots import plot_cost_error

    try:
        m = safety_metrics(trained, n=n, seed=seed, dt=dt, disturbance=disturbance, grid=grid)
    except ValueError as exc:
        raise ValueError(f"grid: {exc}" if grid is not None else str(exc)) from None
    errors = m.pop("_errors")
    name = trained.system.name
    png = try_figure(plot_cost_error, errors, Path(out) / "cost_error.png",
                     f"{name}: safe rate {100 * m['safe_rate']:.1f}% of {m['n']:,}", warn=warn)
    m["histogram"] = None if png is None else str(png)
    write_json(Path(out) / "safety.json", m)
    title = (f"{name} ({trained.config.method}), {m['n']:,} rollouts from {m['starts']}, dt {m['dt']} s, "
             f"disturbance = {m['disturbance']}")
    return SafetyResult(Path(out), title, m, grid is not None)
