"""Time stepping shared by MPC rollouts, closed-loop games and the ISAACS environments.

``integrate(system, x, u, d, dt)`` advances one state by ``dt`` seconds of
forward time with both inputs held constant (zero-order hold), then maps the
result back onto the state manifold with ``system.project``.
"""
from __future__ import annotations

from madr.systems.base import System

INTEGRATORS = ("rk4", "euler")


def integrate(system: System, x, u, d, dt: float, method: str = "rk4"):
    """One step of length ``dt`` (seconds, forward time) with inputs held constant, then ``system.project``."""
    f = lambda s: system.dynamics(s, u, d)
    if method == "euler":
        nxt = x + dt * f(x)
    elif method == "rk4":
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        nxt = x + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    else:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}; got {method!r}")
    return system.project(nxt)
