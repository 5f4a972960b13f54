"""Players. A policy maps a batch of states ``xs`` (B, n) and the game time
``t`` (seconds since the start, scalar) to inputs (B, m); every policy here is
a pure function of those, so games compile end to end.

Sides: ``"evader"`` plays the control u (maximises V), ``"pursuer"`` the
disturbance d (minimises V).
"""
from __future__ import annotations

import itertools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from madr.grid import GridSolution, lifted_value
from madr.learned import require_learned_value
from madr.mpc import MPC
from madr.sets import Box
from madr.systems.base import System

SIDES = ("evader", "pursuer")
LOOKAHEAD_HOLD = 0.2  # seconds the lookahead players hold each candidate input (their default)


def _check_side(side: str):
    if side not in SIDES:
        raise ValueError(f"side must be one of {', '.join(SIDES)}; got {side!r}")


def gradient_policy(system: System, grad_fn: Callable, side: str) -> Callable:
    """Optimal input of ``side`` from ``grad_fn(xs, t) -> grad_x V`` (B, n)."""
    _check_side(side)
    pick = system.optimal_control if side == "evader" else system.optimal_disturbance

    def policy(xs, t):
        return jax.vmap(pick)(xs, grad_fn(xs, t))

    return policy


def value_gradient(trained, time_to_go: str | float = "full", game_duration: float | None = None) -> Callable:
    """grad_x V of a learned value at a fixed time-to-go ('full' = the horizon, a stationary policy, as in the
    paper), a given number of seconds, or 'remaining' = max(duration - t, 0)."""
    T = trained.system.horizon
    model, params = trained.model, trained.params
    grad_one = jax.grad(model.value, argnums=1)

    def tau_of(t):
        if time_to_go == "full":
            return T
        if time_to_go == "remaining":
            if game_duration is None:
                raise ValueError("time_to_go='remaining' needs game_duration")
            return jnp.clip(game_duration - t, 0.0, T)
        return float(time_to_go)

    def grad_fn(xs, t):
        tau = jnp.asarray(tau_of(t), xs.dtype)
        return jax.vmap(lambda x: grad_one(params, x, tau))(xs)

    return grad_fn


def value_player(trained, side: str, time_to_go: str | float = "full", game_duration: float | None = None):
    """The learned value's optimal ``side``; an ISAACS run (no value gradient) plays its actor's mean action."""
    if hasattr(trained, "policy"):
        _check_side(side)
        return trained.policy(side)
    return gradient_policy(trained.system, value_gradient(trained, time_to_go, game_duration), side)


def input_lattice(input_set, levels: int = 3, max_points: int = 729):
    """(P, m) candidate inputs: ``levels`` evenly spaced values per dimension of a ``Box`` (its corners and,
    for odd ``levels``, its centre), all combinations."""
    if not isinstance(input_set, Box):
        raise ValueError(f"a lookahead player needs Box input sets, got {type(input_set).__name__}")
    if levels < 2:
        raise ValueError(f"levels must be >= 2, got {levels}")
    if levels ** input_set.dim > max_points:
        raise ValueError(f"{levels}^{input_set.dim} = {levels ** input_set.dim} candidate inputs exceed "
                         f"{max_points}; use fewer levels")
    axes = [np.linspace(lo, hi, levels) for lo, hi in zip(input_set.lo, input_set.hi)]
    return jnp.asarray(np.array(list(itertools.product(*axes)), np.float32))


def lookahead_policy(system: System, value: Callable, side: str, hold: float, levels: int = 3) -> Callable:
    """One-step minimax on the value itself rather than the sign of its gradient: hold each candidate input
    (``input_lattice``) for ``hold`` seconds (one RK4 step) against each candidate of the other side and play
    the one whose worst next value is best: ``argmax_u min_d V(x(hold))`` for the evader, ``argmin_d max_u``
    for the pursuer. ``value(x, t)``: the value of one state ``hold`` seconds after a decision at game time
    ``t`` (a fixed time-to-go, or one that falls with t). Unlike the bang-bang gradient policy it
    does not chatter where the gradient's component along the input is near zero."""
    from madr.integrate import integrate

    _check_side(side)
    if not hold > 0:
        raise ValueError(f"hold must be > 0 seconds, got {hold}")
    U, D = input_lattice(system.control_set, levels), input_lattice(system.disturbance_set, levels)

    def one(x, t):
        nxt = jax.vmap(lambda u: jax.vmap(lambda d: value(integrate(system, x, u, d, hold), t))(D))(U)  # (U, D)
        if side == "evader":
            return U[jnp.argmax(jnp.min(nxt, axis=1))]
        return D[jnp.argmin(jnp.max(nxt, axis=0))]

    return lambda xs, t: jax.vmap(one, in_axes=(0, None))(xs, t)


def value_lookahead_player(trained, side: str, hold: float = LOOKAHEAD_HOLD, levels: int = 3):
    """``lookahead_policy`` on a learned value at the full horizon (stationary, like ``value_player``)."""
    tau = float(trained.system.horizon)
    return lookahead_policy(trained.system, lambda x, t: trained.model.value(trained.params, x, tau), side, hold,
                            levels)


def grid_value(system: System, grid: GridSolution, tau_index: int = -1, walls: bool = False) -> Callable:
    """``value(x)`` of one state: the (lifted) multilinear grid value at a stored time-to-go (default: the
    last). ``walls=True`` (games with an arena): ``min(V_grid, evader's wall distance)``, since the wall-free
    relative solution does not know the arena."""
    if walls and getattr(system, "arena", None) is None:
        raise ValueError(f"walls=True needs a game with an arena; {system.name} has none")

    def value(x):
        v = lifted_value(grid, x[None], tau_index, system)[0]
        if walls:
            v = jnp.minimum(v, system.arena_distance(system.split(x)[0]))
        return v

    return value


def grid_time_value(system: System, grid: GridSolution) -> Callable:
    """``value(x, tau)`` of one state at any time-to-go within the grid's stored times: the (lifted)
    multilinear grid value, linear in tau between stored times (clipped to the first and last)."""
    taus = jnp.asarray(grid.taus, jnp.float32)
    per_time = [grid_value(system, grid, k) for k in range(len(grid.taus))]

    def value(x, tau):
        vs = jnp.stack([v(x) for v in per_time])
        return jnp.interp(tau, taus, vs)

    return value


def grid_lookahead_player(system: System, grid: GridSolution, side: str, hold: float = LOOKAHEAD_HOLD,
                          tau_index: int = -1, walls: bool = False, levels: int = 3):
    """``lookahead_policy`` on ``grid_value`` (a stored time-to-go, stationary)."""
    value = grid_value(system, grid, tau_index, walls)
    return lookahead_policy(system, lambda x, t: value(x), side, hold, levels)


def grid_player(system: System, grid: GridSolution, side: str, tau_index: int = -1, walls: bool = False):
    """Gradient of ``grid_value`` (walls: its evader would otherwise drive out of the arena)."""
    grad_one = jax.grad(grid_value(system, grid, tau_index, walls))
    return gradient_policy(system, lambda xs, t: jax.vmap(grad_one)(xs), side)


def follow_pursuer(system: System, avoid, follow, eps: float = 0.02):
    """MADR-FOLLOW (paper section III-C): the avoid value's d* while |min_d grad V . w d| >= eps, else the
    follow value's d* (both at the full horizon)."""
    g_avoid = value_gradient(avoid)
    g_follow = value_gradient(follow)

    def policy(xs, t):
        pa, pf = g_avoid(xs, t), g_follow(xs, t)
        d_avoid = jax.vmap(system.optimal_disturbance)(xs, pa)
        d_follow = jax.vmap(system.optimal_disturbance)(xs, pf)
        gain = jax.vmap(lambda x, p, d: p @ (system.w(x) @ d))(xs, pa, d_avoid)
        return jnp.where((jnp.abs(gain) >= eps)[:, None], d_avoid, d_follow)

    return policy


def constant_player(system: System, side: str, value=None):
    """A constant input (default: the input set's centre, e.g. zero turn rate)."""
    _check_side(side)
    s = system.control_set if side == "evader" else system.disturbance_set
    a = jnp.asarray(s.center if value is None else value, jnp.float32)
    return lambda xs, t: jnp.broadcast_to(a, (xs.shape[0], s.dim))


def random_player(system: System, side: str, seed: int = 0, dt: float = 0.05):
    """Uniform random inputs, a fresh draw each step (keyed by the step index)."""
    _check_side(side)
    s = system.control_set if side == "evader" else system.disturbance_set
    base = jax.random.PRNGKey(seed)

    def policy(xs, t):
        key = jax.random.fold_in(base, jnp.round(t / dt).astype(jnp.int32))
        return s.sample(key, (xs.shape[0],))

    return policy


def mpc_player(trained, side: str, samples: int = 50, iterations: int = 5, horizon_steps: int = 10,
               dt: float = 0.05, seed: int = 0):
    """Online sampling-based MPC: re-plans every call with Algorithm 1 (opponent = the learned value's policy,
    cost to go = the learned value at the full horizon) and plays the first input of the best sequence.

    Budget per call and state: ``samples x iterations x horizon_steps`` value gradients.
    """
    _check_side(side)
    require_learned_value(trained, "online MPC needs a learned value function")
    perspective = "control" if side == "evader" else "disturbance"
    mpc = MPC(trained.system, trained.model.value, perspective=perspective, objective=trained.config.objective,
              samples=samples, iterations=iterations, horizon_steps=horizon_steps, dt=dt)
    T = trained.system.horizon
    base = jax.random.PRNGKey(seed)

    def policy(xs, t):
        key = jax.random.fold_in(base, jnp.round(t / dt).astype(jnp.int32))
        taus = jnp.full((xs.shape[0],), T, xs.dtype)
        seqs, _ = mpc.solve(trained.params, key, xs, taus, jnp.asarray(T, xs.dtype))
        return seqs[:, 0]

    policy.budget = samples * iterations * horizon_steps
    return policy
