"""Reach and reach-avoid games: systems that declare a target ``g(x)`` (target set ``g <= 0``) next to ``l(x)``.

Sign conventions as everywhere (``madr.objectives``): the control ``u``
(player I) maximises, the disturbance ``d`` minimises; for the reach-avoid
objective ``V > 0`` means player I can enter the target's interior within
the time-to-go without touching the failure set ``l <= 0`` on the way.
Units: metres, seconds, radians.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from madr.sets import Ball, Box
from madr.systems.base import SlicePanel, System
from madr.systems.simple import Integrator1D


class ReachIntegrator1D(Integrator1D):
    """``Integrator1D``'s x' = u + d, |u| <= u_max, |d| <= d_max, now with u_max > d_max, a target |x| <= radius
    and the failure set x >= wall.

    Closed forms (``exact_value``), with ``rate = u_max - d_max``:
    reach ``V = radius - max(|x| - rate tau, 0)``; reach-avoid ``V = min(V_reach, wall - x)``
    (moving towards the target never brings the state nearer the wall, so the running minimum of ``l`` is
    ``l(x0)``); avoid ``V = wall - x`` (the control can always move away from the wall).
    """

    name = "reach_integrator1d"

    def __init__(self, u_max: float = 1.0, d_max: float = 0.5, radius: float = 0.25, wall: float = 1.5,
                 horizon: float = 1.0, extent: float = 2.0):
        if not u_max > d_max >= 0:
            raise ValueError(f"reach_integrator1d: need u_max > d_max >= 0, got u_max={u_max}, d_max={d_max}")
        if not 0 < radius < wall:
            raise ValueError(f"reach_integrator1d: need 0 < radius < wall, got radius={radius}, wall={wall}")
        self.u_max, self.d_max, self.radius, self.wall = float(u_max), float(d_max), float(radius), float(wall)
        self._setup(state_names=("x",), control_set=Box([-u_max], [u_max]), disturbance_set=Box([-d_max], [d_max]),
                    sampling_box=Box([-extent], [extent]), horizon=horizon)

    # f, g, w: Integrator1D's (x' = u + d)
    def boundary(self, x):
        return self.wall - x[0]

    def target(self, x):
        return jnp.abs(x[0]) - self.radius

    def exact_value(self, x, tau, objective: str = "reach_avoid"):
        """Closed-form ``V(x, tau)`` of ``objective`` at states (..., 1) (see the class docstring)."""
        x = x[..., 0]
        reach = self.radius - jnp.maximum(jnp.abs(x) - (self.u_max - self.d_max) * tau, 0.0)
        if objective == "reach":
            return reach
        if objective == "reach_avoid":
            return jnp.minimum(reach, self.wall - x)
        if objective == "avoid":
            return self.wall - x
        raise ValueError(f"no closed form for objective {objective!r} (allowed: reach, reach_avoid, avoid)")


def _disc_margin(p, centre, radius):
    return jnp.sqrt(jnp.sum((p - jnp.asarray(centre, p.dtype)) ** 2) + 1e-12) - radius


class DubinsGoal3D(System):
    """A Dubins car (x, y, heading) at constant speed reaching a goal disc past a round obstacle, pushed by a
    bounded wind.

    ``x' = v cos(th) + d_x``, ``y' = v sin(th) + d_y``, ``th' = u``; ``|u| <= turn_rate`` (player I, the car),
    ``||d|| <= wind`` (player II). Target ``g = ||p - goal|| - goal_radius``; failure
    ``l = min(||p - obstacle|| - obstacle_radius, arena - |x|, arena - |y|)`` (the obstacle, and the arena's
    walls at the edge of the sampling box). Defaults: speed 1 m/s, turn rate 1.5 rad/s, wind 0.2 m/s, goal
    of radius 0.5 m at (2, 0), obstacle of radius 0.75 m at (0, 0), arena 3 m, horizon 4 s.
    """

    name = "dubins_goal3d"

    def __init__(self, speed: float = 1.0, turn_rate: float = 1.5, wind: float = 0.2, goal_x: float = 2.0,
                 goal_y: float = 0.0, goal_radius: float = 0.5, obstacle_x: float = 0.0, obstacle_y: float = 0.0,
                 obstacle_radius: float = 0.75, arena: float = 3.0, horizon: float = 4.0):
        for key, v in (("speed", speed), ("turn_rate", turn_rate), ("goal_radius", goal_radius),
                       ("obstacle_radius", obstacle_radius), ("arena", arena)):
            if not v > 0:
                raise ValueError(f"dubins_goal3d: {key} must be > 0, got {v}")
        if not wind >= 0:
            raise ValueError(f"dubins_goal3d: wind must be >= 0, got {wind}")
        self.speed, self.turn_rate, self.wind = float(speed), float(turn_rate), float(wind)
        self.goal, self.goal_radius = np.array([goal_x, goal_y], float), float(goal_radius)
        self.obstacle, self.obstacle_radius = np.array([obstacle_x, obstacle_y], float), float(obstacle_radius)
        self.arena = float(arena)
        self._setup(state_names=("x", "y", "theta"), control_set=Box([-turn_rate], [turn_rate]),
                    disturbance_set=Ball([0.0, 0.0], wind),
                    sampling_box=Box([-arena, -arena, -np.pi], [arena, arena, np.pi]), horizon=horizon,
                    angle_dims=(2,))

    def f(self, x):
        return jnp.stack([self.speed * jnp.cos(x[2]), self.speed * jnp.sin(x[2]), jnp.zeros_like(x[2])])

    def g(self, x):
        return jnp.array([[0.0], [0.0], [1.0]], x.dtype)

    def w(self, x):
        return jnp.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], x.dtype)

    def boundary(self, x):
        walls = jnp.minimum(self.arena - jnp.abs(x[0]), self.arena - jnp.abs(x[1]))
        return jnp.minimum(_disc_margin(x[:2], self.obstacle, self.obstacle_radius), walls)

    def target(self, x):
        return _disc_margin(x[:2], self.goal, self.goal_radius)

    def brt_panels(self, n: int = 121):
        """The (x, y) plane at headings 0 (towards the goal) and pi (away from it)."""
        a = np.linspace(-self.arena, self.arena, n)
        X, Y = np.meshgrid(a, a, indexing="ij")
        out = []
        for th, label in ((0.0, "heading 0"), (np.pi / 2, "heading pi/2"), (-np.pi, "heading pi")):
            xs = np.stack([X.ravel(), Y.ravel(), np.full(X.size, th)], -1).astype(np.float32)
            out.append(SlicePanel(f"{self.name}, {label}", xs, a, a, "x [m]", "y [m]"))
        return out


class PlanarDoubleIntegrator4D(System):
    """A point mass in the plane reaching a goal box past a square obstacle, with a bounded force disturbance.

    ``p' = v``, ``v' = u + d``, ``u`` in ``[-accel, accel]^2`` (player I), ``d`` in ``[-push, push]^2``
    (player II). Target ``g = max(|p_x - goal_x|, |p_y - goal_y|) - goal_half`` (a square of half-width
    ``goal_half``); failure ``l = min(max(|p_x|, |p_y|) - obstacle_half, arena - |p_x|, arena - |p_y|)``
    (a square obstacle at the origin and walls). Defaults: accel 1 m/s^2, push 0.3 m/s^2, goal half-width
    0.3 m at (1.3, 0), obstacle half-width 0.4 m, arena 2 m, speeds sampled in [-1.5, 1.5] m/s, horizon 3 s.
    """

    name = "double_integrator_goal4d"

    def __init__(self, accel: float = 1.0, push: float = 0.3, goal_x: float = 1.3, goal_y: float = 0.0,
                 goal_half: float = 0.3, obstacle_half: float = 0.4, arena: float = 2.0, max_speed: float = 1.5,
                 horizon: float = 3.0):
        for key, v in (("accel", accel), ("goal_half", goal_half), ("obstacle_half", obstacle_half),
                       ("arena", arena), ("max_speed", max_speed)):
            if not v > 0:
                raise ValueError(f"double_integrator_goal4d: {key} must be > 0, got {v}")
        if not 0 <= push < accel:
            raise ValueError(f"double_integrator_goal4d: need 0 <= push < accel, got push={push}, accel={accel}")
        self.accel, self.push = float(accel), float(push)
        self.goal, self.goal_half = np.array([goal_x, goal_y], float), float(goal_half)
        self.obstacle_half, self.arena = float(obstacle_half), float(arena)
        self._setup(state_names=("px", "py", "vx", "vy"), control_set=Box([-accel] * 2, [accel] * 2),
                    disturbance_set=Box([-push] * 2, [push] * 2),
                    sampling_box=Box([-arena, -arena, -max_speed, -max_speed], [arena, arena, max_speed, max_speed]),
                    horizon=horizon)

    def f(self, x):
        return jnp.stack([x[2], x[3], jnp.zeros_like(x[2]), jnp.zeros_like(x[3])])

    def g(self, x):
        return jnp.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], x.dtype)

    def w(self, x):
        return self.g(x)

    def boundary(self, x):
        obstacle = jnp.maximum(jnp.abs(x[0]), jnp.abs(x[1])) - self.obstacle_half
        walls = jnp.minimum(self.arena - jnp.abs(x[0]), self.arena - jnp.abs(x[1]))
        return jnp.minimum(obstacle, walls)

    def target(self, x):
        goal = jnp.asarray(self.goal, x.dtype)
        return jnp.max(jnp.abs(x[:2] - goal)) - self.goal_half

    def brt_panels(self, n: int = 81):
        """The (px, py) plane at rest, moving right at 1 m/s, and moving left at 1 m/s."""
        a = np.linspace(-self.arena, self.arena, n)
        X, Y = np.meshgrid(a, a, indexing="ij")
        out = []
        for vx, label in ((0.0, "at rest"), (1.0, "vx = +1 m/s"), (-1.0, "vx = -1 m/s")):
            xs = np.stack([X.ravel(), Y.ravel(), np.full(X.size, vx), np.zeros(X.size)], -1).astype(np.float32)
            out.append(SlicePanel(f"{self.name}, {label}", xs, a, a, "px [m]", "py [m]"))
        return out
