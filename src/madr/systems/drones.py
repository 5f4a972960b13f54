"""20D drone pursuit-evasion (the paper's 20D drone benchmark; the model is written out below).

Each drone ``s = [x, v_x, th_x, w_x, y, v_y, th_y, w_y, z, v_z]`` (m, m/s,
rad, rad/s) with inputs ``(S_x, S_y, T_z)`` in ``[-1, 1]^2 x [0.25, 1]``:
``x' = v_x, v_x' = g tan th_x - c v_x, th_x' = w_x - d1 th_x,
w_x' = -d0 th_x + n0 S_max S_x`` (the same for y), ``z' = v_z,
v_z' = (k_T / m) T_max T_z - g``. ``project`` clips |v| <= 2, |w| <= 2,
|th| <= 0.3. The evader's inputs are u, the pursuer's d.

Capture set: the lower half of an ellipsoid under the pursuer (downwash),
horizontal semi-axis ``a`` = 0.25 m, vertical ``b`` = 0.75 m. With
``r = p_e - p_p``: ``sqrt(r_x^2 + r_y^2 + k^2 r_z^2) - a`` where ``k = a / b``
below the pursuer and 1 above it (plain distance to a ball of radius a), a
C1 blend at ``r_z = 0``.
"""
from __future__ import annotations

import inspect

import jax.numpy as jnp
import numpy as np

from madr.sets import Box
from madr.systems.game import Agent, PursuitEvasionGame, both_in_arena

ARENA = ((-4.0, -2.0, 0.2), (4.0, 2.0, 2.0))


class NearHoverDrone(Agent):
    def __init__(self, gravity: float = 9.81, d0: float = 20.0, d1: float = 4.5, n0: float = 18.0,
                 k_thrust: float = 0.83, mass: float = 1.0, drag: float = 0.3, tilt_max: float = 0.15,
                 thrust_max: float = 14.0, thrust_min_frac: float = 0.25, v_max: float = 2.0, w_max: float = 2.0,
                 th_max: float = 0.3):
        self.gravity, self.d0, self.d1, self.n0 = gravity, d0, d1, n0
        self.k_thrust, self.mass, self.drag, self.tilt_max, self.thrust_max = k_thrust, mass, drag, tilt_max, thrust_max
        self.v_max, self.w_max, self.th_max = v_max, w_max, th_max
        self.state_names = ("x", "v_x", "th_x", "w_x", "y", "v_y", "th_y", "w_y", "z", "v_z")
        self.input_set = Box([-1.0, -1.0, thrust_min_frac], [1.0, 1.0, 1.0])
        self.sampling_box = Box([-4.5, -2, -0.3, -2, -2.5, -2, -0.3, -2, 0.0, -2],
                                [4.5, 2, 0.3, 2, 2.5, 2, 0.3, 2, 2.2, 2])
        self.position_dims = (0, 4, 8)
        lim = np.full(10, np.inf)
        lim[[1, 5, 9]] = v_max
        lim[[3, 7]] = w_max
        lim[[2, 6]] = th_max
        self._limit = lim

    def f(self, s):
        g, c, d0, d1 = self.gravity, self.drag, self.d0, self.d1
        return jnp.stack([
            s[1], g * jnp.tan(s[2]) - c * s[1], s[3] - d1 * s[2], -d0 * s[2],
            s[5], g * jnp.tan(s[6]) - c * s[5], s[7] - d1 * s[6], -d0 * s[6],
            s[9], jnp.full_like(s[9], -g),
        ])

    def g(self, s):
        G = jnp.zeros((10, 3), s.dtype)
        G = G.at[3, 0].set(self.n0 * self.tilt_max).at[7, 1].set(self.n0 * self.tilt_max)
        return G.at[9, 2].set(self.k_thrust / self.mass * self.thrust_max)

    def project(self, s):
        lim = jnp.asarray(self._limit, s.dtype)
        return jnp.clip(s, -lim, lim)


class Drone20D(PursuitEvasionGame):
    """Evader drone (u) against pursuer drone (d); l = min(downwash capture distance, arena distance).

    Matchup protocols: ``random`` (uniform, both in the arena, not captured) and ``near`` (needs a value:
    random starts with 0 < V(x, T) < 0.1 whose downwash capture distance is at least ``near_wall`` m below
    the evader's distance to the walls, so that the contested margin is the pursuer's, not the arena's).
    """

    initial_state_protocols = ("random", "near")
    initial_state_text = {"near": "initial states with 0 < V < 0.1 and the pursuer's downwash nearer than the "
                                  "walls by 0.5 m"}

    def __init__(self, downwash_radius: float = 0.25, downwash_height: float = 0.75, horizon: float = 1.0,
                 arena=ARENA, **drone_params):
        if not (downwash_radius > 0 and downwash_height > 0):
            raise ValueError("downwash_radius and downwash_height must be > 0 m")
        super().__init__(NearHoverDrone(**drone_params), NearHoverDrone(**drone_params), name="drone20d",
                         capture_radius=downwash_radius, horizon=horizon, arena=arena)
        self.downwash_radius, self.downwash_height = float(downwash_radius), float(downwash_height)

    def initial_states(self, protocol: str, n: int, seed: int = 0, value=None, reduction_options=None):
        if protocol != "near":
            return super().initial_states(protocol, n, seed, value, reduction_options)
        if value is None:
            raise ValueError("initial states 'near' (0 < V < 0.1, downwash nearer than the walls) need a value")
        import jax

        from madr.batching import rejection_sample

        def draw(r):
            return np.asarray(self.sample_states(jax.random.fold_in(jax.random.PRNGKey(seed), r), 50 * n))

        @jax.jit
        def pursuer_first(xs):  # in the arena, not captured, the downwash nearer than the walls
            xe, xp = jax.vmap(self.split)(xs)
            capture = jax.vmap(self.capture_distance)(xe, xp)
            walls = jax.vmap(self.arena_distance)(xe)
            return both_in_arena(self, xs) & (capture > 0) & (capture <= walls - self.near_wall)

        def accept(x):
            ok = np.asarray(pursuer_first(jnp.asarray(x)))
            v = np.asarray(value(x))  # every candidate: one batch shape, so a jitted value compiles once
            return ok & (v > 0) & (v < 0.1)

        what = "near initial states (0 < V < 0.1, downwash nearer than the walls)"
        return rejection_sample(draw, accept, n, 200, what)[0]

    def capture_distance(self, xe, xp):
        r = self.evader.position(xe) - self.pursuer.position(xp)
        a, b = self.downwash_radius, self.downwash_height
        k = jnp.where(r[2] < 0, a / b, 1.0)
        return jnp.sqrt(r[0] ** 2 + r[1] ** 2 + (k * r[2]) ** 2 + 1e-12) - a


# Drone20D passes ``**drone_params`` on to both drones: declare the full list for ``system_params`` checks.
Drone20D.system_parameters = tuple(
    [p for p in inspect.signature(Drone20D.__init__).parameters if p not in ("self", "drone_params")]
    + [p for p in inspect.signature(NearHoverDrone.__init__).parameters if p != "self"])
