"""Certified safe sets by scenario optimisation, against a chosen adversary.

What is certified: the set ``S_delta = {x in sampling box : V(x, tau) >= delta}``
(``tau`` = time-to-go, default the horizon T). The claim is about the
**closed loop** "player I plays the value's optimal control ``u*(x, tau - t)``
(or, with ``policy="lookahead"``, its one-step minimax lookahead; zero-order
hold over ``dt``, RK4), player II plays the named adversary", run
for ``tau`` seconds, and about **states drawn uniformly from S_delta**: with
confidence ``1 - beta`` (over the draw of the samples), the probability that
such a state reaches ``l <= 0`` at one of the steps ``t = 0, dt, ..., tau`` is
at most ``epsilon`` (for the avoid objective; for another, a violation is a
rollout whose payoff is not positive, ``Objective.event`` says what success is:
for reach-avoid, entering the target ``g < 0`` at some step with ``l > 0`` at
every step up to it). A rollout whose state or ``l`` goes non-finite counts as
a violation and is also reported on its own (``nonfinite_rollouts``). It says
nothing about adversaries other than the one played, about states outside the
sampling box, or about what happens between the steps.

Procedure (two stages, so the certifying samples are independent of the
choice of ``delta``):

1. calibration: ``n_cal`` states uniform in ``{V >= 0}`` are rolled out; the
   candidate levels are 0 and the values just above each violating state's V;
   ``delta`` is the smallest candidate at which the calibration violation rate
   ``r`` would leave ``r n + 3 sqrt(r n)`` violations among ``n`` fresh samples
   within the allowed count;
2. certification: ``n`` fresh states uniform in ``S_delta`` are rolled out,
   ``k`` of them violate, and ``epsilon_hat = 1 - BetaInv(beta'; n - k, k + 1)``
   (``madr.evaluate.scenario``). If ``epsilon_hat > epsilon`` the samples join
   the pool and the next level is tried, at most ``attempts`` times; each test
   runs at ``beta' = beta / attempts`` (union bound), so the reported
   certificate holds at ``1 - beta`` overall.
"""
from __future__ import annotations

import sys
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from madr.batching import map_chunks
from madr.evaluate import scenario as S
from madr.objectives import get_objective
from madr.policies import LOOKAHEAD_HOLD
from madr.rollout import rollout_min_l, rollout_payoff  # noqa: F401 (re-exported)
from madr.systems.base import System

ADVERSARIES = ("value", "mpc")


def sample_level_set(system: System, value_batch: Callable, delta: float, n: int, key, batch: int = 50_000,
                     max_samples: int = 100_000_000, upper: float = np.inf):
    """n states uniform in ``{x in box : delta <= V(x) <= upper}`` by rejection, with their values (at most
    ``max_samples`` box samples: a level set below ~n / max_samples of the box is refused)."""
    xs_out, vs_out, total = [], [], 0
    rounds = -(-max_samples // batch)
    for r in range(rounds):
        xs = np.asarray(system.sample_states(jax.random.fold_in(key, r), batch))
        v = np.asarray(value_batch(xs))
        keep = (v >= delta) & (v <= upper)
        xs_out.append(xs[keep])
        vs_out.append(v[keep])
        total += int(keep.sum())
        if total >= n:
            return np.concatenate(xs_out)[:n], np.concatenate(vs_out)[:n]
        if r == 9 and total * rounds < 10 * n:  # at this acceptance the budget cannot be met: stop early
            break
    where = f"V >= {delta:.4g}" if upper == np.inf else f"{delta:.4g} <= V <= {upper:.4g}"
    raise ValueError(f"only {total} of {(r + 1) * batch:,} box samples have {where} (share "
                     f"{total / ((r + 1) * batch):.2e}); the level set is too small to draw {n} states from "
                     f"within {max_samples:,} samples")


def choose_level(values: np.ndarray, violated: np.ndarray, floor: float, n: int, k_allowed: int) -> float:
    """Smallest candidate level >= ``floor`` at which the pool's violation rate would pass with n fresh samples.

    Candidates: ``floor`` and ``nextafter(V_i, inf)`` for each violating V_i >= floor (the level that
    just excludes it). Passing: ``r n + 3 sqrt(r n) <= k_allowed`` with r = violations / states above the level.
    """
    bad = np.sort(values[violated & (values >= floor)])
    cands = np.concatenate([[floor], np.nextafter(bad, np.inf)])
    v_sorted = np.sort(values)
    above = len(values) - np.searchsorted(v_sorted, cands, side="left")     # states with V >= c
    bad_above = len(bad) - np.searchsorted(bad, cands, side="left")           # violations with V >= c
    rate = np.where(above > 0, bad_above / np.maximum(above, 1), 0.0)
    expected = rate * n + 3.0 * np.sqrt(rate * n)
    ok = expected <= k_allowed
    return float(cands[np.argmax(ok)]) if ok.any() else float(cands[-1])


def certify(system: System, value_batch: Callable, control: Callable, adversary: Callable, *, epsilon: float = 1e-3,
            beta: float = 1e-10, n: int = 100_000, n_cal: int | None = None, tau: float | None = None,
            dt: float = 0.05, chunk: int = 10_000, attempts: int = 3, volume_samples: int = 200_000, seed: int = 0,
            progress: bool = True, objective: str = "avoid") -> dict:
    """Two-stage scenario certificate of ``{V(x, tau) >= delta}``; see the module docstring.

    ``value_batch(xs) -> V(xs, tau)`` (B,); ``control`` / ``adversary`` are policies ``(xs, t) -> inputs``.
    Returns a dict (``delta``, ``k``, ``n``, ``epsilon_hat``, volumes, per-attempt records, the level curve).
    """
    from tqdm.auto import tqdm

    S.check_levels(epsilon, beta)
    if not (isinstance(attempts, int) and attempts >= 1):
        raise ValueError(f"attempts must be an integer >= 1, got {attempts!r}")
    beta_test = beta / attempts
    n_need = S.min_samples(epsilon, beta_test)
    if n < n_need:
        raise ValueError(f"n={n} is too small for any certificate at epsilon={epsilon:g}, beta={beta:g}: even 0 "
                         f"violations give epsilon={S.scenario_epsilon(n, 0, beta_test):.3g}; need n >= {n_need}")
    tau = float(system.horizon if tau is None else tau)
    n_cal = n if n_cal is None else int(n_cal)
    if n_cal < 1:
        raise ValueError(f"n_cal must be >= 1, got {n_cal}")
    k_allowed = S.max_violations(n, epsilon, beta_test)
    t0 = time.perf_counter()
    key = jax.random.PRNGKey(seed)
    value_batch = jax.jit(value_batch)
    chunk = max(1, chunk)
    box = np.asarray(system.sample_states(jax.random.fold_in(key, 10_001), volume_samples))
    v_box = map_chunks(value_batch, box, 50_000, jit=False)
    run = rollout_payoff(system, control, adversary, tau, dt, objective)
    bar = tqdm(total=n_cal + n, disable=not progress, desc="verify rollouts", unit="state", smoothing=0.1)

    x_cal, v_cal = sample_level_set(system, value_batch, 0.0, n_cal, jax.random.fold_in(key, 1))
    low_cal = map_chunks(run, x_cal, chunk, jit=False, progress=bar.update)
    bad_cal, nonfinite_cal = low_cal <= 0, int(np.isneginf(low_cal).sum())
    pool_v, pool_bad = v_cal, bad_cal
    delta = choose_level(pool_v, pool_bad, 0.0, n, k_allowed)
    if progress:
        bar.write(f"calibration: {int(bad_cal.sum())} of {n_cal} states from V >= 0 fail; first level {delta:.4g}",
                  file=sys.stderr)  # progress, like the bar: stdout stays the result (``--json``)
    records, certified = [], False
    for a in range(attempts):
        if a:
            bar.total += n
            bar.refresh()
        xs, vs = sample_level_set(system, value_batch, delta, n, jax.random.fold_in(key, 100 + a))
        low = map_chunks(run, xs, chunk, jit=False, progress=bar.update)
        bad = low <= 0
        k = int(bad.sum())
        eps_hat = S.scenario_epsilon(n, k, beta_test)
        records.append({"delta": delta, "k": k, "n": n, "epsilon_hat": eps_hat,
                        "nonfinite": int(np.isneginf(low).sum())})
        if progress:
            bar.write(f"attempt {a + 1}: delta {delta:.4g}, k {k} of {n}, epsilon_hat {eps_hat:.3g} "
                      f"({'certified' if eps_hat <= epsilon else 'not yet'})", file=sys.stderr)
        if eps_hat <= epsilon:
            certified = True
            break
        pool_v, pool_bad = np.concatenate([pool_v, vs]), np.concatenate([pool_bad, bad])
        delta = choose_level(pool_v, pool_bad, np.nextafter(delta, np.inf), n, k_allowed)
    bar.close()
    last = records[-1]
    levels = np.linspace(0.0, max(2.0 * last["delta"], float(np.quantile(v_box[v_box >= 0], 0.5)) if (v_box >= 0).any()
                                  else 1.0), 101)
    v_sorted_box = np.sort(v_box)
    curve = 1.0 - np.searchsorted(v_sorted_box, levels, side="left") / len(v_box)
    cal_above = np.array([max(int((v_cal >= c).sum()), 1) for c in levels])
    cal_rate = np.array([int((bad_cal & (v_cal >= c)).sum()) for c in levels]) / cal_above
    return {
        "objective": objective, "event": get_objective(objective).event,
        "certified": certified, "delta": last["delta"], "k": last["k"], "n": n, "epsilon": epsilon, "beta": beta,
        "epsilon_hat": last["epsilon_hat"], "beta_per_test": beta_test, "attempts": records, "k_allowed": k_allowed,
        "n_calibration": n_cal, "calibration_violations": int(bad_cal.sum()), "tau": tau, "dt": dt,
        "nonfinite_rollouts": last["nonfinite"], "calibration_nonfinite": nonfinite_cal,
        "value_nonfinite_share": float(np.mean(~np.isfinite(v_box))),
        "certified_volume": float(np.mean(v_box >= last["delta"])), "uncorrected_volume": float(np.mean(v_box >= 0)),
        "volume_samples": volume_samples, "wall_s": time.perf_counter() - t0, "rollouts": n_cal + n * len(records),
        "curve": {"delta": levels.tolist(), "volume": curve.tolist(), "calibration_rate": cal_rate.tolist()},
    }


# ----- building the closed loop from a run ---------------------------------------------------------------------
POLICIES = ("gradient", "lookahead", "online-mpc")


def value_control(trained, tau: float, policy: str = "gradient", hold: float = LOOKAHEAD_HOLD, mpc_samples: int = 50,
                  mpc_iterations: int = 5, mpc_horizon_steps: int = 10, mpc_dt: float = 0.05, seed: int = 0):
    """(player I, description) for a game of ``tau`` seconds: ``gradient`` = the value's optimal control
    ``u*(x, tau - t)``; ``lookahead`` = ``policies.lookahead_policy`` on ``V(., tau - t - hold)``;
    ``online-mpc`` = ``policies.mpc_player`` (receding-horizon sampling-based MPC over V, re-planned at
    every step, the value's d* as its model of player II)."""
    from madr import policies as P

    if policy == "gradient":
        return P.value_player(trained, "evader", "remaining", tau), "value's optimal control (remaining time-to-go)"
    if policy == "lookahead":
        s, model, params = trained.system, trained.model, trained.params
        value = lambda x, t: model.value(params, x, jnp.clip(tau - t - hold, 0.0, s.horizon))
        return (P.lookahead_policy(s, value, "evader", hold),
                f"value's one-step minimax lookahead (hold {hold:g} s, remaining time-to-go)")
    if policy == "online-mpc":
        u = P.mpc_player(trained, "evader", samples=mpc_samples, iterations=mpc_iterations,
                         horizon_steps=mpc_horizon_steps, dt=mpc_dt, seed=seed + 1)
        return u, (f"online-mpc: receding-horizon sampling-based MPC over the value (N={mpc_samples}, "
                   f"K={mpc_iterations}, H={mpc_horizon_steps} x {mpc_dt:g} s), re-planned every step")
    raise ValueError(f"policy must be one of {', '.join(POLICIES)}; got {policy!r}")


def closed_loop(trained, adversary: str, tau: float, dt: float, mpc_samples: int = 50, mpc_iterations: int = 5,
                mpc_horizon_steps: int = 10, mpc_dt: float = 0.05, seed: int = 0, policy: str = "gradient"):
    """(control, adversary policy, description) for ``trained``'s control (``value_control``) against
    ``adversary``.

    ``adversary``: ``value`` (the value's worst-case disturbance at the remaining time-to-go), ``mpc`` (the
    online adversarial sampling-based MPC of ``madr.mpc`` as player II, re-planning every step, the value as
    its cost to go and its model of player I), or a run directory whose player II is played (a learned value's
    ``d*`` at the remaining time-to-go, or an ISAACS disturbance actor's mean action).
    """
    from pathlib import Path

    from madr import policies as P
    from madr.evaluate.players import run_pursuer

    u, _ = value_control(trained, tau, policy, mpc_samples=mpc_samples, mpc_iterations=mpc_iterations,
                         mpc_horizon_steps=mpc_horizon_steps, mpc_dt=mpc_dt, seed=seed)
    if adversary == "value":
        return u, P.value_player(trained, "pursuer", "remaining", tau), "value: the value's own worst-case d*"
    if adversary == "mpc":
        d = P.mpc_player(trained, "pursuer", samples=mpc_samples, iterations=mpc_iterations,
                         horizon_steps=mpc_horizon_steps, dt=mpc_dt, seed=seed)
        return u, d, (f"mpc: online adversarial sampling-based MPC (N={mpc_samples}, K={mpc_iterations}, "
                      f"H={mpc_horizon_steps} x {mpc_dt:g} s), re-planned every {dt:g} s")
    if Path(adversary).exists():
        d, other = run_pursuer(trained, adversary, "remaining", tau)
        return u, d, f"run {adversary}: its player II ({other.config.method})"
    raise ValueError(f"adversary must be value, mpc or a run directory; got {adversary!r}")


class _Shifted:
    """A learned value lowered by ``delta`` (so ``V - delta > 0`` is the certified set), for ``brt_metrics``."""

    def __init__(self, trained, delta: float):
        self.system, self.config, self._t, self._d = trained.system, trained.config, trained, float(delta)

    def value(self, xs, taus):
        return self._t.value(xs, taus) - self._d


def grid_check(trained, grid, tau: float, delta: float) -> dict:
    """False-safe / false-unsafe fractions of the uncorrected (V > 0) and certified (V > delta) sets against a
    grid solution, on the Dubins paper slice or uniform box samples (``madr.evaluate.brt``)."""
    from madr.evaluate.brt import brt_metrics

    return {"uncorrected": brt_metrics(trained, grid, tau=tau), "certified": brt_metrics(_Shifted(trained, delta),
                                                                                      grid, tau=tau)}
