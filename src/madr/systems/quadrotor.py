"""13D quadrotor in wind (the paper's quadrotor benchmark; the model is written out below).

State ``[p (3), q = (q_w, q_x, q_y, q_z), v (3), w (3)]``; SI units, body
rates in rad/s. ``p' = v``, ``q' = 0.5 q (x) (0, w)``,
``v' = (C_T / m) F b3(q) + (0, 0, -g) + d_F``,
``w' = (u_wx - (5/9) w_y w_z, u_wy + (5/9) w_x w_z, u_wz) + d_tau``.
Control ``u = (F, u_wx, u_wy, u_wz)``; disturbance (wind) ``d = (d_F, d_tau)``.

``l(x)``: horizontal clearance between the rotor disk (radius ``arm_length``,
normal b3) and the vertical pillar of radius ``pillar_radius`` at the origin,
``|rho| - R - r sqrt(1 - (b3 . rho_hat)^2)`` with ``rho = (p_x, p_y)``: the
disk's support in the direction of the pillar, a lower bound on the true
clearance, exact as ``r / |rho| -> 0``. ``|rho|`` is smoothed at the axis.

Optional flight envelope (off by default, so the reference game is
unchanged): with ``speed_limit`` (m/s) and/or ``altitude_limit`` (m),
``l = min(clearance, speed_limit - |v|, altitude_limit - |p_z|)``, so flying
faster than the limit or leaving the altitude band is failure too. Both
limits keep the safe set inside the sampling box (``|v| <= 5`` m/s,
``|p_z| <= 3`` m), the domain a value is trained on; the reference game's
unbounded z and v let a value's bang-bang control leave it.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from madr.sets import Box
from madr.systems.base import System

Q = slice(3, 7)


def quat_multiply(a, b):
    """Hamilton product a (x) b, quaternions as (w, x, y, z)."""
    aw, av = a[0], a[1:]
    bw, bv = b[0], b[1:]
    return jnp.concatenate([jnp.reshape(aw * bw - av @ bv, (1,)), aw * bv + bw * av + jnp.cross(av, bv)])


def rotation_matrix(q):
    """Body-to-world rotation of a unit quaternion (w, x, y, z); columns are b1, b2, b3."""
    w, x, y, z = q
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def b3(q):
    """Thrust axis: b3(q) = (2(q_w q_y + q_x q_z), 2(q_y q_z - q_w q_x), 1 - 2 q_x^2 - 2 q_y^2)."""
    w, x, y, z = q
    return jnp.stack([2 * (w * y + x * z), 2 * (y * z - w * x), 1 - 2 * x * x - 2 * y * y])


class Quadrotor13D(System):
    name = "quadrotor13d"

    def __init__(self, mass: float = 1.0, thrust_coeff: float = 1.0, gravity: float = 9.8, arm_length: float = 0.17,
                 pillar_radius: float = 0.5, thrust_min: float = -20.0, thrust_max: float = 20.0,
                 rate_max=(8.0, 8.0, 4.0), wind_force: float = 1.0, wind_torque: float = 1.0, horizon: float = 1.0,
                 speed_limit: float | None = None, altitude_limit: float | None = None):
        if speed_limit is not None and not 0 < speed_limit <= 5:
            raise ValueError(f"speed_limit must be in (0, 5] m/s (inside the sampling box), got {speed_limit}")
        if altitude_limit is not None and not 0 < altitude_limit <= 3:
            raise ValueError(f"altitude_limit must be in (0, 3] m (inside the sampling box), got {altitude_limit}")
        self.speed_limit = None if speed_limit is None else float(speed_limit)
        self.altitude_limit = None if altitude_limit is None else float(altitude_limit)
        if not mass > 0:
            raise ValueError(f"mass must be > 0 kg, got {mass}")
        if not thrust_max > thrust_min:
            raise ValueError(f"thrust_max must exceed thrust_min, got {thrust_min}..{thrust_max}")
        self.mass, self.thrust_coeff, self.gravity = float(mass), float(thrust_coeff), float(gravity)
        self.arm_length, self.pillar_radius = float(arm_length), float(pillar_radius)
        rate_max = np.asarray(rate_max, float)
        self._setup(
            state_names=("p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z"),
            control_set=Box(np.r_[thrust_min, -rate_max], np.r_[thrust_max, rate_max]),
            disturbance_set=Box(np.r_[[-wind_force] * 3, [-wind_torque] * 3], np.r_[[wind_force] * 3, [wind_torque] * 3]),
            sampling_box=Box([-3, -3, -3, -1, -1, -1, -1, -5, -5, -5, -5, -5, -5], [3, 3, 3, 1, 1, 1, 1, 5, 5, 5, 5, 5, 5]),
            horizon=horizon,
        )

    def f(self, x):
        q, v, w = x[Q], x[7:10], x[10:13]
        qdot = 0.5 * quat_multiply(q, jnp.concatenate([jnp.zeros(1, x.dtype), w]))
        vdot = jnp.array([0.0, 0.0, -self.gravity], x.dtype)
        k = 5.0 / 9.0
        wdot = jnp.stack([-k * w[1] * w[2], k * w[0] * w[2], jnp.zeros_like(w[0])])
        return jnp.concatenate([v, qdot, vdot, wdot])

    def g(self, x):
        G = jnp.zeros((13, 4), x.dtype)
        G = G.at[7:10, 0].set(self.thrust_coeff / self.mass * b3(x[Q]))
        return G.at[10:13, 1:4].set(jnp.eye(3, dtype=x.dtype))

    def w(self, x):
        W = jnp.zeros((13, 6), x.dtype)
        return W.at[7:10, 0:3].set(jnp.eye(3, dtype=x.dtype)).at[10:13, 3:6].set(jnp.eye(3, dtype=x.dtype))

    def evaluation_subsets(self, xs):
        """The high-speed subset: |v| >= 3 m/s and moving towards the pillar (v . p_xy < 0)."""
        xs = np.asarray(xs)
        v = xs[:, 7:10]
        towards = -(xs[:, 0] * v[:, 0] + xs[:, 1] * v[:, 1]) > 0
        fast = (np.linalg.norm(v, axis=1) >= 3.0) & towards
        return {"high_speed": (fast, "|v| >= 3, towards the pillar")}

    def boundary(self, x):
        q = x[Q] / jnp.sqrt(jnp.sum(x[Q] ** 2) + 1e-12)
        rho = jnp.sqrt(x[0] ** 2 + x[1] ** 2 + 1e-8)
        direction = jnp.stack([x[0] / rho, x[1] / rho, jnp.zeros_like(rho)])
        tilt = b3(q) @ direction
        reach = self.arm_length * jnp.sqrt(jnp.clip(1.0 - tilt**2, 0.0, 1.0) + 1e-12)
        l = rho - self.pillar_radius - reach
        if self.speed_limit is not None:
            l = jnp.minimum(l, self.speed_limit - jnp.sqrt(jnp.sum(x[7:10] ** 2) + 1e-12))
        if self.altitude_limit is not None:
            l = jnp.minimum(l, self.altitude_limit - jnp.abs(x[2]))
        return l

    def project(self, x):
        q = x[Q] / jnp.sqrt(jnp.sum(x[Q] ** 2) + 1e-12)
        return x.at[Q].set(q)

    @property
    def encoding_dim(self) -> int:
        return 3 + 9 + 3 + 3

    def encode(self, x):
        """Scaled p, v, w and the rotation matrix of the normalised quaternion (even in q: q and -q agree)."""
        q = x[Q] / jnp.sqrt(jnp.sum(x[Q] ** 2) + 1e-12)
        return jnp.concatenate([x[0:3] / 3.0, rotation_matrix(q).reshape(-1), x[7:10] / 5.0, x[10:13] / 5.0])


class QuadrotorGoal13D(Quadrotor13D):
    """The 13D quadrotor in wind with a goal past the pillar: a reach-avoid game (no grid can check it).

    Target ``g = ||p - goal|| - goal_radius`` (a ball around ``goal``, default (1.5, 0, 0) m, radius 0.5 m,
    just behind the pillar seen from -x); failure as for ``quadrotor13d`` (the rotor disk touching the
    pillar, and the envelope where one is set). Every other parameter is ``Quadrotor13D``'s.
    """

    name = "quadrotor13d_goal"

    def __init__(self, goal_x: float = 1.5, goal_y: float = 0.0, goal_z: float = 0.0, goal_radius: float = 0.5,
                 mass: float = 1.0, thrust_coeff: float = 1.0, gravity: float = 9.8, arm_length: float = 0.17,
                 pillar_radius: float = 0.5, thrust_min: float = -20.0, thrust_max: float = 20.0,
                 rate_max=(8.0, 8.0, 4.0), wind_force: float = 1.0, wind_torque: float = 1.0, horizon: float = 1.0,
                 speed_limit: float | None = None, altitude_limit: float | None = None):
        if not goal_radius > 0:
            raise ValueError(f"goal_radius must be > 0 m, got {goal_radius}")
        super().__init__(mass, thrust_coeff, gravity, arm_length, pillar_radius, thrust_min, thrust_max, rate_max,
                         wind_force, wind_torque, horizon, speed_limit, altitude_limit)
        self.goal, self.goal_radius = np.array([goal_x, goal_y, goal_z], float), float(goal_radius)

    def target(self, x):
        return jnp.sqrt(jnp.sum((x[0:3] - jnp.asarray(self.goal, x.dtype)) ** 2) + 1e-12) - self.goal_radius

