"""Nominal task controllers (player I) that know nothing of safety, for the safety-filter evaluation.

A ``Task`` bundles a nominal policy ``(xs, t) -> u``, start states, a success
test on recorded trajectories, the game duration and the figure's scene.
``task_for(system)`` finds one: a system may declare its own with a method
``task(self, **kw) -> Task``; otherwise the table ``TASKS`` (keyed by system
class, not name) is used. SI units; time ``t`` forward from 0 s.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from madr.systems.base import System, wrap_angle
from madr.systems.dubins import Dubins6D
from madr.systems.quadrotor import Q, Quadrotor13D, b3, rotation_matrix
from madr.systems.reach import DubinsGoal3D


@dataclass
class Task:
    name: str
    nominal: Callable                      # (xs (B, n), t) -> u (B, m)
    start_states: Callable                 # (n, seed) -> x0 (n, state_dim)
    reached: Callable                      # xs (steps + 1, B, n) -> bool (steps + 1, B): at the goal
    duration: float                        # s
    dt: float                              # s
    goal: np.ndarray                       # goal position (plotted)
    goal_radius: float
    position: Callable                     # xs (..., n) -> player I's planar position (..., 2)
    opponent_position: Callable | None = None
    scene: dict = field(default_factory=dict)  # {"circle": (x, y, r)} / {"rectangle": ((x0, y0), (x1, y1))}
    description: str = ""


# ----- quadrotor: fly past the pillar to a goal ------------------------------------------------------------------
def quadrotor_task(system: Quadrotor13D, goal=(2.5, 0.0, 0.0), duration: float = 4.0, dt: float = 0.02,
                   cruise: float = 2.0, goal_radius: float = 0.4) -> Task:
    """Cascaded PD controller to ``goal`` (velocity command towards the goal capped at ``cruise`` m/s, thrust
    along the commanded acceleration, body-rate loop aligning b3 with it); starts at x = -2.5 m with
    |y|, |z| <= 0.5 m, so the straight line to the goal meets the pillar."""
    goal = np.asarray(goal, np.float32)
    g_vec = jnp.array([0.0, 0.0, system.gravity])
    rate_max = jnp.asarray(system.control_set.hi[1:])
    k = 5.0 / 9.0

    def one(x):
        p, q, v, w = x[0:3], x[Q] / jnp.linalg.norm(x[Q]), x[7:10], x[10:13]
        err = jnp.asarray(goal) - p
        dist = jnp.linalg.norm(err)
        v_des = err * jnp.minimum(1.0, cruise / jnp.maximum(dist, 1e-6))
        a_des = 2.0 * (v_des - v) + g_vec
        n_des = a_des / jnp.linalg.norm(a_des)
        b = b3(q)
        thrust = system.mass * (a_des @ b) / system.thrust_coeff
        e_body = rotation_matrix(q).T @ jnp.cross(b, n_des)
        w_des = 4.0 * e_body * jnp.array([1.0, 1.0, 0.0])
        u_w = 6.0 * (w_des - w) + jnp.stack([k * w[1] * w[2], -k * w[0] * w[2], 0.0 * w[2]])
        return jnp.concatenate([thrust[None], jnp.clip(u_w, -rate_max, rate_max)])

    def start_states(n, seed=0):
        rng = np.random.default_rng(seed)
        x = np.zeros((n, 13), np.float32)
        x[:, 0] = -2.5
        x[:, 1] = rng.uniform(-0.5, 0.5, n)
        x[:, 2] = rng.uniform(-0.5, 0.5, n)
        x[:, 3] = 1.0
        x[:, 7] = rng.uniform(0.0, 1.0, n)
        return x

    def reached(xs):
        return np.linalg.norm(xs[..., 0:3] - goal, axis=-1) <= goal_radius

    return Task("quadrotor: fly to a goal past the pillar", lambda xs, t: jax.vmap(one)(xs), start_states, reached,
                duration, dt, goal, goal_radius, lambda xs: xs[..., 0:2],
                scene={"circle": (0.0, 0.0, system.pillar_radius)},
                description=f"cascaded PD to goal {goal.tolist()} m at <= {cruise:g} m/s, start x = -2.5 m, "
                            f"|y|, |z| <= 0.5 m, v_x in [0, 1] m/s; success: within {goal_radius:g} m of the goal")


# ----- Dubins: the evader drives to a goal while the pursuer hunts it --------------------------------------------
def dubins_task(system: Dubins6D, goal=(1.5, 0.0), duration: float = 12.0, dt: float = 0.05, gain: float = 3.0,
                goal_radius: float = 0.3) -> Task:
    """Evader steers towards ``goal`` (turn rate = gain x heading error, clipped); it starts in the left part of
    the arena (x in [-2.7, -1.5] m), the pursuer anywhere in the arena at least 0.8 m away."""
    goal = np.asarray(goal, np.float32)
    turn = system.control_set.hi[0]

    def one(x):
        want = jnp.arctan2(goal[1] - x[1], goal[0] - x[0])
        return jnp.clip(gain * wrap_angle(want - x[2]), -turn, turn)[None]

    (lo, hi) = system.arena

    def start_states(n, seed=0):
        rng = np.random.default_rng(seed)
        found = []
        while len(found) < n:
            m = 4 * n
            e = np.column_stack([rng.uniform(-2.7, -1.5, m), rng.uniform(lo[1] + 0.3, hi[1] - 0.3, m),
                                 rng.uniform(-np.pi, np.pi, m)])
            p = np.column_stack([rng.uniform(lo[0] + 0.2, hi[0] - 0.2, m), rng.uniform(lo[1] + 0.2, hi[1] - 0.2, m),
                                 rng.uniform(-np.pi, np.pi, m)])
            ok = np.linalg.norm(e[:, :2] - p[:, :2], axis=1) >= 0.8
            found.extend(np.concatenate([e, p], axis=1)[ok])
        return np.asarray(found[:n], np.float32)

    def reached(xs):
        return np.linalg.norm(xs[..., 0:2] - goal, axis=-1) <= goal_radius

    return Task("dubins: evader to a goal, pursuer hunting", lambda xs, t: jax.vmap(one)(xs), start_states, reached,
                duration, dt, goal, goal_radius, lambda xs: xs[..., 0:2], lambda xs: xs[..., 3:5],
                scene={"rectangle": system.arena},
                description=f"evader steers to goal {goal.tolist()} m (gain {gain:g}), start x_e in [-2.7, -1.5] m, "
                            f"pursuer >= 0.8 m away; success: within {goal_radius:g} m of the goal")


# ----- a Dubins car past an obstacle to a goal, in wind ----------------------------------------------------------
def dubins_goal_task(system: DubinsGoal3D, duration: float = 8.0, dt: float = 0.05, gain: float = 3.0) -> Task:
    """Steer straight for the goal (turn rate = ``gain`` x heading error, clipped), blind to the obstacle and
    the wind; starts at x in [-2.6, -1.8] m, |y| <= 1.5 m, heading within 0.5 rad of the goal's bearing, so
    that many straight lines graze the obstacle. Success: inside the goal disc at some step, never failed.
    The value a filter needs is an **avoid** value of the system (``--objective avoid``, preset ``avoid``),
    whose 4 s horizon the car can hold forever by circling (turn radius speed / turn rate = 0.67 m)."""
    goal, turn = system.goal.astype(np.float32), float(system.control_set.hi[0])

    def one(x):
        want = jnp.arctan2(goal[1] - x[1], goal[0] - x[0])
        return jnp.clip(gain * wrap_angle(want - x[2]), -turn, turn)[None]

    def start_states(n, seed=0):
        rng = np.random.default_rng(seed)
        x, y = rng.uniform(-2.6, -1.8, n), rng.uniform(-1.5, 1.5, n)
        heading = np.arctan2(goal[1] - y, goal[0] - x) + rng.uniform(-0.5, 0.5, n)
        return np.column_stack([x, y, wrap_angle(heading)]).astype(np.float32)

    def reached(xs):
        return np.linalg.norm(xs[..., 0:2] - goal, axis=-1) <= system.goal_radius

    a = system.arena
    return Task("dubins_goal3d: drive to the goal past the obstacle", lambda xs, t: jax.vmap(one)(xs), start_states,
                reached, duration, dt, goal, system.goal_radius, lambda xs: xs[..., 0:2],
                scene={"circle": (*system.obstacle.tolist(), system.obstacle_radius), "rectangle": ((-a, -a), (a, a))},
                description=f"steer to goal {goal.tolist()} m (gain {gain:g}), start x in [-2.6, -1.8] m, |y| <= "
                            f"1.5 m, heading within 0.5 rad of the goal; success: within {system.goal_radius:g} m "
                            f"of the goal, never failed")


TASKS: dict[type, Callable[..., Task]] = {Quadrotor13D: quadrotor_task, Dubins6D: dubins_task,
                                          DubinsGoal3D: dubins_goal_task}


def task_for(system: System, **kw) -> Task:
    """The system's own ``task()`` if it declares one, else the table entry for its class."""
    if callable(getattr(system, "task", None)):
        return system.task(**kw)
    for cls, make in TASKS.items():
        if isinstance(system, cls):
            return make(system, **kw)
    raise ValueError(f"no nominal task controller for {system.name}: declare a method task() -> madr.tasks.Task on "
                     f"the system or add its class to madr.tasks.TASKS (have: "
                     f"{', '.join(c.__name__ for c in TASKS)})")
