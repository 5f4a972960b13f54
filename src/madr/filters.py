"""Runtime safety filters for player I (the controller, who maximises V).

A filter wraps a user's nominal policy ``nominal(xs, t) -> u`` (B, m) and a
value ``value(x, tau)`` (one state, time-to-go ``tau`` in seconds; safe set
``V > 0``). It is itself a policy ``(xs, t) -> u``, so it plays in
``madr.simulate.simulate``, matchups and Python code; ``filter.decide(xs, t)``
also returns where it intervened. Both filters read the value at one fixed
time-to-go (default: the horizon T), i.e. they are stationary, like the
paper's policies.

* ``least_restrictive``: the nominal input where ``V(x, tau) > threshold``,
  the value's optimal input ``u* = argmax_u grad V . g u`` otherwise. With
  ``lookahead = h > 0`` seconds the nominal input must also keep
  ``V > threshold`` at the state reached by holding it for ``h`` against the
  value's worst-case disturbance ``d*(x)`` (one RK4 step): the check a
  zero-order-hold loop of period h needs, since the plain switch acts only
  after a step has already crossed the level.
* ``minimal_change``: the input closest to the nominal one (Euclidean) such
  that the value cannot fall faster than ``rate (V - threshold)`` whatever the
  disturbance does:
  ``grad V . (f + g u + w d) >= -rate (V - threshold)`` for all d in D, i.e.
  the linear constraint ``a . u >= b`` with ``a = g^T grad V`` and
  ``b = -rate (V - threshold) - grad V . f + support_D(-w^T grad V)``.
  For a ``Box`` the projection onto ``box ∩ {a . u >= b}`` is
  ``clip(u0 + lambda a)`` with the smallest ``lambda >= 0`` meeting the
  constraint, found exactly on the piecewise-linear path; for a ``Ball`` it
  is closed form (halfspace, ball, or the circle where both are active).
  Where no input meets the constraint the filter plays ``argmax_u a . u``.

Both take ``domain(x) -> bool`` (for example ``system.in_domain``, the box
the value was trained on): where it is false the value's ``V > threshold``
is extrapolation, not evidence, so the filter does not hand control to the
nominal policy there and plays the value's optimal input (``u*``, which is
``argmax_u a . u`` as well). ``None`` trusts the value everywhere.

With a reach-avoid value (``madr.objectives``) the same filters keep
``V(x, tau) > threshold`` at the fixed ``tau``: in continuous time every
visited state keeps, against the worst-case disturbance, a way to enter the
target within ``tau`` seconds without touching the failure set (safety, and
a target that stays reachable). They do not make the system arrive: the
nominal policy may loiter while V stays positive. A value read at a
time-to-go that falls with the game (``value(x, T - t)``) guarantees arrival
within T, at the price of overriding the nominal policy more as the
deadline nears.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from madr.integrate import integrate
from madr.learned import require_learned_value
from madr.sets import Ball, Box
from madr.systems.base import System


def project_box_halfspace(u0, a, b, box: Box):
    """argmin ||u - u0|| over ``box ∩ {a . u >= b}`` for one input (m,); ``argmax_box a . u`` if empty."""
    lo, hi = jnp.asarray(box.lo, u0.dtype), jnp.asarray(box.hi, u0.dtype)
    u0 = jnp.clip(u0, lo, hi)
    path = lambda lam: jnp.clip(u0 + lam * a, lo, hi)
    # Breakpoints: lambda at which a coordinate hits its bound in the direction of a.
    safe_a = jnp.where(a == 0, 1.0, a)
    bp = jnp.where(a > 0, (hi - u0) / safe_a, jnp.where(a < 0, (lo - u0) / safe_a, 0.0))
    lams = jnp.sort(jnp.concatenate([jnp.zeros(1, u0.dtype), jnp.maximum(bp, 0.0)]))
    h = jax.vmap(lambda lam: a @ path(lam))(lams)  # nondecreasing along the path
    j = jnp.argmax(h >= b)  # first breakpoint that meets the constraint (0 if none)
    j = jnp.maximum(j, 1)
    h0, h1, l0, l1 = h[j - 1], h[j], lams[j - 1], lams[j]
    lam = l0 + jnp.where(h1 > h0, (b - h0) / jnp.where(h1 > h0, h1 - h0, 1.0), 0.0) * (l1 - l0)
    feasible_at_start = a @ u0 >= b
    reachable = h[-1] >= b
    extreme = jnp.where(a > 0, hi, jnp.where(a < 0, lo, u0))
    return jnp.where(feasible_at_start, u0, jnp.where(reachable, path(lam), extreme))


def project_ball_halfspace(u0, a, b, ball: Ball):
    """argmin ||u - u0|| over ``ball ∩ {a . u >= b}`` (closed form); ``argmax_ball a . u`` if empty."""
    c = jnp.asarray(ball.center, u0.dtype)
    R = ball.radius
    aa = jnp.maximum(a @ a, 1e-30)
    into_ball = lambda v: c + (v - c) * jnp.minimum(1.0, R / jnp.maximum(jnp.linalg.norm(v - c), 1e-30))
    u_half = u0 + jnp.maximum(0.0, b - a @ u0) / aa * a          # projection onto the halfspace
    u_ball = into_ball(u0)                                        # projection onto the ball
    # Both active: the circle {a . u = b} ∩ sphere, centre c_h, radius r_h.
    dist = (b - a @ c) / jnp.sqrt(aa)
    c_h = c + (b - a @ c) / aa * a
    r_h = jnp.sqrt(jnp.maximum(R**2 - dist**2, 0.0))
    off = u0 + (b - a @ u0) / aa * a - c_h  # u0 projected onto the hyperplane, relative to the circle's centre
    n_off = jnp.linalg.norm(off)
    u_circle = c_h + r_h * off / jnp.maximum(n_off, 1e-30)
    extreme = ball.extreme_point(a)
    in_ball = jnp.linalg.norm(u_half - c) <= R * (1 + 1e-6)
    ball_ok = a @ u_ball >= b
    feasible = dist <= R
    out = jnp.where(in_ball, u_half, jnp.where(ball_ok, u_ball, u_circle))
    return jnp.where(feasible, out, extreme)


def project_halfspace(u0, a, b, input_set):
    """Closest input of ``input_set`` to ``u0`` with ``a . u >= b`` (Box or Ball)."""
    if isinstance(input_set, Box):
        return project_box_halfspace(u0, a, b, input_set)
    if isinstance(input_set, Ball):
        return project_ball_halfspace(u0, a, b, input_set)
    raise ValueError(f"minimal-change filter supports Box and Ball input sets, got {type(input_set).__name__}")


def _clip_nominal(system: System, u):
    return system.control_set.clip(u)


class SafetyFilter:
    """A filtered policy: ``filter(xs, t) -> u`` (B, m); ``filter.decide(xs, t) -> (u, intervened (B,))``."""

    def __init__(self, decide: Callable, kind: str, description: str):
        self.decide, self.kind, self.description = decide, kind, description

    def __call__(self, xs, t):
        return self.decide(xs, t)[0]


def _trusted(domain: Callable | None, x):
    return jnp.asarray(True) if domain is None else jnp.asarray(domain(x))


def _domain_note(domain) -> str:
    return "" if domain is None else "; u* outside the value's domain"


def least_restrictive_rule(system: System, value: Callable, threshold: float = 0.0, lookahead: float = 0.0,
                           domain: Callable | None = None) -> Callable:
    """The least-restrictive filter's decision for one state, a pure function
    ``rule(x, u_nominal, tau, u_fallback=None) -> (u, intervened)``: ``u_nominal`` clipped to the control set
    where ``V(x, tau) > threshold`` (with ``lookahead`` > 0 s also after holding it that long against ``d*(x)``)
    and ``domain(x)`` holds; elsewhere ``u_fallback`` if given, else the value's optimal input
    ``u* = argmax_u grad V . g u``. ``madr export`` serialises this function, so the deployed filter is this one."""
    if not lookahead >= 0:
        raise ValueError(f"lookahead must be >= 0 (seconds), got {lookahead}")
    vg = jax.value_and_grad(value)

    def rule(x, u_nominal, tau, u_fallback=None):
        u_nom = _clip_nominal(system, u_nominal)
        tt = jnp.asarray(tau, x.dtype)
        v, p = vg(x, tt)
        keep = (v > threshold) & _trusted(domain, x)
        if lookahead > 0:
            ahead = integrate(system, x, u_nom, system.optimal_disturbance(x, p), lookahead)
            keep = keep & (value(ahead, tt) > threshold)
        safe = system.optimal_control(x, p) if u_fallback is None else u_fallback
        return jnp.where(keep, u_nom, safe), ~keep

    return rule


def least_restrictive(system: System, value: Callable, nominal: Callable, threshold: float = 0.0,
                      tau: float | None = None, lookahead: float = 0.0,
                      domain: Callable | None = None, fallback: Callable | None = None,
                      fallback_name: str = "u*") -> SafetyFilter:
    """Nominal input where ``V(x, tau) > threshold`` (and, if ``lookahead`` > 0 s, where V stays above it after
    holding the nominal input that long against ``d*(x)``) and ``domain(x)`` holds; elsewhere the value's
    optimal input u*, or ``fallback(xs, t)`` (a policy, e.g. the value's lookahead or online MPC) if given.
    The per-state decision is ``least_restrictive_rule``."""
    rule = least_restrictive_rule(system, value, threshold, lookahead, domain)
    tau = float(system.horizon if tau is None else tau)

    def decide(xs, t):
        u_nom = nominal(xs, t)
        taus = jnp.full(xs.shape[0], tau, xs.dtype)
        if fallback is None:
            return jax.vmap(rule)(xs, u_nom, taus)
        return jax.vmap(rule)(xs, u_nom, taus, fallback(xs, t))

    ahead = f", {lookahead:g} s ahead" if lookahead > 0 else ""
    note = _domain_note(domain).replace("u*", fallback_name) if fallback is not None else _domain_note(domain)
    return SafetyFilter(decide, "least-restrictive",
                        f"least-restrictive, V(x, {tau:g}) > {threshold:g}{ahead}{note}"
                        + (f"; {fallback_name} where it intervenes" if fallback is not None else ""))


def minimal_change(system: System, value: Callable, nominal: Callable, rate: float = 1.0, threshold: float = 0.0,
                   tau: float | None = None, tol: float = 1e-6, domain: Callable | None = None) -> SafetyFilter:
    """The input nearest the nominal one with ``dV/dt >= -rate (V - threshold)`` against every disturbance, where
    ``domain(x)`` holds; the value's optimal input u* elsewhere."""
    if not rate > 0:
        raise ValueError(f"rate must be > 0 (1/s), got {rate}")
    tau = float(system.horizon if tau is None else tau)
    vg = jax.value_and_grad(value)

    def one(x, u_nom):
        v, p = vg(x, jnp.asarray(tau, x.dtype))
        a = system.g(x).T @ p
        b = -rate * (v - threshold) - p @ system.f(x) + system.disturbance_set.support(-(system.w(x).T @ p))
        u = jnp.where(_trusted(domain, x), project_halfspace(u_nom, a, b, system.control_set),
                      system.optimal_control(x, p))
        scale = jnp.maximum(1.0, jnp.linalg.norm(u_nom))
        return u, jnp.linalg.norm(u - u_nom) > tol * scale

    def decide(xs, t):
        u_nom = _clip_nominal(system, nominal(xs, t))
        return jax.vmap(one)(xs, u_nom)

    return SafetyFilter(decide, "minimal-change",
                        f"minimal-change, dV/dt >= -{rate:g} (V - {threshold:g}) at tau = {tau:g}"
                        f"{_domain_note(domain)}")


def value_of_run(trained) -> Callable:
    """``value(x, tau)`` of a learned-value run (ISAACS runs have no value gradient in x to filter with)."""
    require_learned_value(trained, "a safety filter needs a learned value function")
    model, params = trained.model, trained.params
    return lambda x, tau: model.value(params, x, tau)
