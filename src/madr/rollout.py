"""The closed-loop rollout engine: batched zero-order-hold games, traced once, for every caller.

Both players act on the state at the start of each step, ``u = control(x, t)`` and ``d = adversary(x, t)``
with ``t = k dt`` seconds of game time (forward from 0), held for ``dt``; the state advances by RK4 and the
system's ``project`` (``madr.integrate``). What a caller keeps of a step is its own ``per_step``:
trajectories (``madr.simulate``), margins for an objective's payoff or a running ``min l``
(``madr.evaluate.verify``, ISAACS's leaderboards), the inputs played (``madr.evaluate.exploitability``).
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from madr.integrate import integrate
from madr.objectives import get_objective
from madr.systems.base import System


def play(system: System, control: Callable, adversary: Callable, x0, steps: int, dt: float,
         per_step: Callable, acc=None):
    """``steps`` steps of the closed loop from ``x0`` (B, n), inside a ``lax.scan`` (call it under ``jit``).

    ``per_step(acc, x_next, u, d) -> (acc, out)`` sees each step's next states and the inputs that made them;
    returns ``(x_end, acc, outs)`` with ``outs`` stacked over steps (leading axis ``steps``).
    """
    step = jax.vmap(lambda s, a, b: integrate(system, s, a, b, dt))

    def body(carry, k):
        x, acc = carry
        t = k * dt
        u = control(x, t)
        d = adversary(x, t)
        nxt = step(x, u, d)
        acc, out = per_step(acc, nxt, u, d)
        return (nxt, acc), out

    (x_end, acc), outs = jax.lax.scan(body, (x0, acc), jnp.arange(steps))
    return x_end, acc, outs


def steps_of(duration: float, dt: float) -> int:
    """The number of ``dt`` steps in ``duration`` seconds (at least one, else ``ValueError``)."""
    steps = int(round(duration / dt))
    if steps < 1:
        raise ValueError(f"duration must be at least one step of dt={dt}, got {duration}")
    return steps


def failure_margin(system: System, x):
    """``l(x)`` of one state, ``-inf`` where the state or ``l`` is not finite (non-finite is failure)."""
    l = system.boundary(x)
    ok = jnp.isfinite(l) & jnp.all(jnp.isfinite(x))
    return jnp.where(ok, l, -jnp.inf)


def batch_failure_margin(system: System, xs):
    """``failure_margin`` of states (B, n) -> (B,)."""
    return jax.vmap(lambda x: failure_margin(system, x))(xs)


def rollout_payoff(system: System, control: Callable, adversary: Callable, duration: float, dt: float,
                   objective: str = "avoid"):
    """Compiled ``x0 (B, n) -> payoff`` (B,) of the closed loop over the steps ``t = 0, dt, .., duration``:
    the objective's payoff of the trajectory's margins (``madr.objectives``; ``min_t l(x(t))`` for avoid),
    positive iff the rollout did what the objective asks. ``-inf`` for a rollout whose state, ``l`` or
    target margin went non-finite at any step (a violation, never a pass)."""
    steps = steps_of(duration, dt)
    if objective == "avoid":
        return _rollout_min_l(system, control, adversary, steps, dt)
    outcome = _margins_outcome(system, control, adversary, steps, dt, get_objective(objective))

    @jax.jit
    def run(x0):
        return outcome(x0)[0]

    return run


class Outcome(NamedTuple):
    """What ``rollout_outcome`` returns for each start (B,): ``payoff`` (``rollout_payoff``'s), ``failed_first``
    (bool: the failure set ``l <= 0`` touched at or before the first step inside the target ``h > 0``, or at any
    step if the target was never entered; with no target, at any step), ``left_domain`` (bool: at some step,
    the start's included, the state was outside the domain while ``l > 0``: where a value is extrapolated)."""

    payoff: jax.Array
    failed_first: jax.Array
    left_domain: jax.Array


def rollout_outcome(system: System, control: Callable, adversary: Callable, duration: float, dt: float,
                    objective: str, domain: Callable | None = None):
    """Compiled ``x0 (B, n) -> Outcome`` of the closed loop (``Outcome``'s fields), for any objective.

    ``payoff`` is ``rollout_payoff``'s to the bit (``tests/test_objectives.py`` checks it). A finite rollout of
    reach-avoid fails iff it touched the failure set first or never entered the target, so ``failed_first``
    splits its failures; for reach (which ignores ``l``) it is all false; for avoid it is ``payoff <= 0`` where
    finite. ``domain(xs) -> (B,) bool`` is where the states are trusted (default ``system.in_domain``: the
    sampling box a learned value was trained on); a wall at its edge is a failure, not an exit."""
    obj = get_objective(objective)
    steps, domain = steps_of(duration, dt), (system.in_domain if domain is None else domain)
    if not obj.needs_target:
        return jax.jit(_min_l_outcome(system, control, adversary, steps, dt, domain))
    return jax.jit(_margins_outcome(system, control, adversary, steps, dt, obj, domain))


def _margins_outcome(system: System, control: Callable, adversary: Callable, steps: int, dt: float, obj,
                     domain: Callable | None = None):
    """``x0 -> (payoff, failed_first)`` traced (the body of ``rollout_payoff``); with ``domain``, ``x0 ->
    Outcome`` (of ``rollout_outcome``), the exits carried beside the margins."""
    margins = jax.vmap(lambda x: obj.margins(system, x))

    def finite_margins(x):
        l, h = margins(x)
        ok = jnp.isfinite(l) & jnp.isfinite(h) & jnp.all(jnp.isfinite(x), axis=1)
        return l, h, ok

    exits = lambda x, l, ok: ~domain(x) & ok & (l > 0)

    def outcome(x0):
        if domain is None:  # traced as before the exits were carried: rollout_payoff's program is unchanged
            keep, start = (lambda acc, nxt, u, d: (acc, finite_margins(nxt))), None
        else:
            def keep(left, nxt, u, d):
                l, h, ok = finite_margins(nxt)
                return left | exits(nxt, l, ok), (l, h, ok)

            l0, _, ok0 = finite_margins(x0)
            start = exits(x0, l0, ok0)
        _, left, (ls, hs, oks) = play(system, control, adversary, x0, steps, dt, keep, start)
        l0, h0, ok0 = finite_margins(x0)
        ls, hs = jnp.concatenate([l0[None], ls]), jnp.concatenate([h0[None], hs])
        payoff = obj.trajectory_payoff(ls, hs)[0]
        inside = hs > 0
        not_yet = (jnp.cumsum(inside, axis=0) - inside) == 0  # no step strictly before this one was inside
        failed_first = jnp.any((ls <= 0) & not_yet, axis=0) if obj.uses_failure else jnp.zeros(payoff.shape, bool)
        payoff = jnp.where(ok0 & jnp.all(oks, axis=0), payoff, -jnp.inf)
        return (payoff, failed_first) if domain is None else Outcome(payoff, failed_first, left)

    return outcome


def _min_l_outcome(system: System, control: Callable, adversary: Callable, steps: int, dt: float, domain: Callable):
    """``x0 -> Outcome`` of the avoid objective: ``_rollout_min_l``'s running minimum with the exits beside it."""
    def carry(acc, x):
        l = batch_failure_margin(system, x)
        return jnp.minimum(acc[0], l), acc[1] | (~domain(x) & (l > 0))

    def outcome(x0):
        l0 = batch_failure_margin(system, x0)
        _, (low, left), _ = play(system, control, adversary, x0, steps, dt,
                                 lambda acc, nxt, u, d: (carry(acc, nxt), None), (l0, ~domain(x0) & (l0 > 0)))
        return Outcome(low, low <= 0, left)

    return outcome


def _rollout_min_l(system: System, control: Callable, adversary: Callable, steps: int, dt: float):
    """``x0 -> min over the steps 0..steps of failure_margin``, carried (constant memory in ``steps``)."""
    lower = lambda low, nxt, u, d: (jnp.minimum(low, batch_failure_margin(system, nxt)), None)
    return jax.jit(lambda x0: play(system, control, adversary, x0, steps, dt, lower,
                                   batch_failure_margin(system, x0))[1])


def rollout_min_l(system: System, control: Callable, adversary: Callable, duration: float, dt: float):
    """``rollout_payoff`` of the avoid objective: ``x0 (B, n) -> min over steps of l(x(t))`` (B,), ``-inf`` for
    a rollout whose state or ``l`` went non-finite (``failure_margin``)."""
    return rollout_payoff(system, control, adversary, duration, dt, "avoid")
