"""What a value measures along a trajectory: the avoid, follow, reach and reach-avoid objectives.

Conventions (``docs/conventions.md`` derives them): player I (the control
``u``) **maximises**, player II (the disturbance ``d``) minimises, and for
every objective ``V > 0`` means player I wins. ``l(x) <= 0`` is the failure
set (``System.boundary``); ``g(x) <= 0`` the target (``System.target``), and
``h = -g`` is its margin (``h > 0`` inside the target). Over a game of
``tau`` seconds (time-to-go), with ``x(s)`` the state ``s`` seconds in:

* ``avoid``: ``min_s l(x(s))``, positive iff the failure set is never touched;
* ``follow``: ``max_s l(x(s))`` (MADR-FOLLOW's pursuer keeps it small);
* ``reach``: ``max_s h(x(s))``, positive iff the target's interior is entered;
* ``reach_avoid``: ``max_s min(h(x(s)), min_{r <= s} l(x(r)))``, positive iff
  the target's interior is entered at some ``s`` with ``l > 0`` up to ``s``.

Each is one backward recursion over a trajectory's margins,
``J_k = backward(l_k, h_k, J_{k+1})`` with ``J_{K+1} = neutral`` (or the cost to
go), so that one function serves the grid (its value postprocessor is
``backward(l, h, V)``), the terminal value (``V(x, 0) = backward(l, h,
neutral)``), MPC rollouts and closed-loop scores. The HJI variational
inequality in time-to-go, with ``pde = dV/dtau - H(x, grad V)``, replaces each
``min(l, .)`` by ``max(., V - l)`` and each ``max(h, .)`` by ``min(., V - h)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp


@dataclass(frozen=True)
class Objective:
    """One objective (see the module docstring). ``backward(l, h, later)`` and ``residual(pde, v, l, h)``
    act elementwise on arrays; ``h`` is ignored unless ``needs_target``."""

    name: str
    backward: Callable
    neutral: float
    residual: Callable
    needs_target: bool
    uses_failure: bool
    win: str     # what V > 0 means, for player I
    event: str   # what a closed-loop rollout must do to count as a success

    def terminal(self, l, h):
        """``V(x, 0)``: the payoff of a game of zero seconds."""
        return self.backward(l, h, jnp.asarray(self.neutral, jnp.result_type(l)))

    def margins(self, system, x):
        """``(l(x), h(x))`` of one state; ``h = l`` (unused) for an objective without a target."""
        l = system.boundary(x)
        return l, (-system.target(x) if self.needs_target else l)

    def terminal_value(self, system, x):
        """``V(x, 0)`` of one state of ``system``."""
        return self.terminal(*self.margins(system, x))

    def trajectory_payoff(self, ls, hs, later=None, valid=None):
        """Payoff of every suffix of a trajectory: ``ls``, ``hs`` (K, ...) margins at steps ``0..K-1``;
        ``later`` the payoff after the last step (default ``neutral``: the game ends there); ``valid``
        (K, ...) bool: steps past a game's end pass the later payoff through unchanged. Returns (K, ...)
        with ``[0]`` the whole trajectory's payoff."""
        if later is None:
            later = jnp.full(ls.shape[1:], self.neutral, ls.dtype)
        if valid is None:
            valid = jnp.ones(ls.shape, bool)

        def step(after, inp):
            l, h, ok = inp
            here = jnp.where(ok, self.backward(l, h, after), after)
            return here, here

        _, suffix = jax.lax.scan(step, jnp.broadcast_to(later, ls.shape[1:]).astype(ls.dtype), (ls, hs, valid),
                                 reverse=True)
        return suffix


def _avoid_residual(pde, v, l, h):
    return jnp.maximum(pde, v - l)


def _follow_residual(pde, v, l, h):
    return jnp.minimum(pde, v - l)


def _reach_residual(pde, v, l, h):
    return jnp.minimum(pde, v - h)


def _reach_avoid_residual(pde, v, l, h):
    return jnp.maximum(jnp.minimum(pde, v - h), v - l)


OBJECTIVE_TABLE = {
    "avoid": Objective("avoid", lambda l, h, later: jnp.minimum(l, later), float("inf"), _avoid_residual,
                       False, True, "player I keeps the state out of the failure set l <= 0 for tau seconds",
                       "l > 0 at every step t = 0, dt, ..., tau"),
    "follow": Objective("follow", lambda l, h, later: jnp.maximum(l, later), float("-inf"), _follow_residual,
                        False, True, "the largest l over tau seconds is positive (MADR-FOLLOW's value)",
                        "l > 0 at some step t = 0, dt, ..., tau"),
    "reach": Objective("reach", lambda l, h, later: jnp.maximum(h, later), float("-inf"), _reach_residual,
                       True, False, "player I drives the state into the target's interior g < 0 within tau "
                       "seconds", "g < 0 at some step t = 0, dt, ..., tau"),
    "reach_avoid": Objective("reach_avoid", lambda l, h, later: jnp.minimum(l, jnp.maximum(h, later)),
                             float("-inf"), _reach_avoid_residual, True, True,
                             "player I drives the state into the target's interior g < 0 within tau seconds "
                             "without touching the failure set l <= 0 on the way",
                             "g < 0 at some step t_k <= tau with l > 0 at every step t = 0, dt, ..., t_k"),
}
OBJECTIVES = tuple(OBJECTIVE_TABLE)


def get_objective(name: str) -> Objective:
    """The objective called ``name`` (``ValueError``, one line, for another name)."""
    try:
        return OBJECTIVE_TABLE[name]
    except (KeyError, TypeError):
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}; got {name!r}") from None


def check_objective_for_system(name: str, system) -> Objective:
    """The objective, refused (``ValueError``, one line) where it needs a target that ``system`` lacks."""
    objective = get_objective(name)
    if objective.needs_target and not system.has_target:
        raise ValueError(f"objective {name} needs a target g(x) (target = g <= 0); {system.name} declares none "
                         f"(define target(x) on the system; allowed objectives here: avoid, follow)")
    return objective
