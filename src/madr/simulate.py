"""Batched closed-loop games.

Both players act on the state at the start of each step (zero-order hold)
and the state advances by RK4 with step ``dt`` followed by the system's
``project``. Time ``t`` runs forward from 0 (seconds of game time).

Events, checked at every step including ``t = 0``: ``failure`` (l <= 0, the
table's "capture"); for pursuit-evasion games also ``capture`` (capture
distance <= 0) and ``exit`` (the evader outside the arena) separately.
Times are the first step at which an event holds, ``inf`` if never.

Non-finite is failure: a step whose state or ``l`` is NaN or infinite counts
as ``l = -inf`` (and, for games, as a capture), so no score can call a run
that blew up safe; ``nonfinite_time`` records when it first happened.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from madr.rollout import batch_failure_margin, failure_margin, play, steps_of  # noqa: F401 (re-exported)
from madr.systems.base import System
from madr.systems.game import PursuitEvasionGame

Policy = Callable  # (xs (B, n), t scalar) -> inputs (B, m)


class GameResult(NamedTuple):
    xs: np.ndarray            # (steps + 1, B, n); only the final states (1, B, n) when record=False
    ls: np.ndarray            # (steps + 1, B)
    failure_time: np.ndarray  # (B,), first t with l <= 0
    capture_time: np.ndarray  # (B,), first t with capture distance <= 0 (games only, else = failure_time)
    exit_time: np.ndarray     # (B,), first t with the evader outside the arena (games only, else inf)
    dt: float
    nonfinite_time: np.ndarray | None = None  # (B,), first t with a non-finite state or l (counted as failure)


def _events(system: System, xs):
    """(l, capture distance, arena distance) of one state, ``-inf`` where the state is not finite."""
    l = failure_margin(system, xs)
    if isinstance(system, PursuitEvasionGame):
        xe, xp = system.split(xs)
        cap = jnp.where(jnp.isfinite(l), system.capture_distance(xe, xp), -jnp.inf)
        ext = system.arena_distance(xe)
        return l, cap, ext
    return l, l, jnp.asarray(jnp.inf, xs.dtype)


def simulate(system: System, control: Policy, disturbance: Policy, x0, duration: float, dt: float = 0.05,
             record: bool = True) -> GameResult:
    """Play ``control`` (player I) against ``disturbance`` (player II) from states ``x0`` (B, n)."""
    steps = steps_of(duration, dt)
    x0 = jnp.asarray(x0, jnp.float32)
    ev = jax.vmap(lambda x: _events(system, x))

    @jax.jit
    def run(x0):
        keep = lambda acc, nxt, u, d: (acc, (nxt if record else None, *ev(nxt)))
        x_end, _, (xs, ls, caps, exits) = play(system, control, disturbance, x0, steps, dt, keep)
        l0, c0, e0 = ev(x0)
        xs = jnp.concatenate([x0[None], xs]) if record else x_end[None]
        return (xs, jnp.concatenate([l0[None], ls]),
                jnp.concatenate([c0[None], caps]), jnp.concatenate([jnp.broadcast_to(e0, c0.shape)[None],
                                                                     jnp.broadcast_to(exits, caps.shape)]))

    xs, ls, caps, exits = (np.asarray(a) for a in run(x0))
    times = np.arange(steps + 1) * dt

    def first(mask):
        hit = mask.any(axis=0)
        return np.where(hit, times[np.argmax(mask, axis=0)], np.inf)

    return GameResult(xs, ls, first(ls <= 0), first(caps <= 0), first(exits <= 0), dt, first(np.isneginf(ls)))
