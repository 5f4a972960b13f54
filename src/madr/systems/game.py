"""Two agents composed into a pursuit-evasion game.

The evader's input is the game's control ``u`` (maximises the value), the
pursuer's input is the game's disturbance ``d`` (minimises it). The state is
``[x_evader, x_pursuer]`` and the dynamics are block-diagonal:
``f = [f_e; f_p]``, ``g = [g_e; 0]``, ``w = [0; g_p]``.

``l(x) = min(capture_distance(x_e, x_p), evader's signed distance to the
arena walls)``; the walls bind the evader only.
"""
from __future__ import annotations

from typing import Sequence

import jax.numpy as jnp
import numpy as np

from madr.sets import Box, InputSet
from madr.batching import rejection_sample
from madr.systems.base import System, wrap_angle


class Agent:
    """Input-affine single agent: ``dx/dt = f(x) + g(x) a``, a in ``input_set``."""

    state_names: tuple[str, ...]
    input_set: InputSet
    sampling_box: Box
    angle_dims: tuple[int, ...] = ()
    position_dims: tuple[int, ...] = ()

    def f(self, x):
        raise NotImplementedError

    def g(self, x):
        raise NotImplementedError

    def project(self, x):
        if not self.angle_dims:
            return x
        mask = np.zeros(len(self.state_names), bool)
        mask[list(self.angle_dims)] = True
        return jnp.where(mask, wrap_angle(x), x)

    def position(self, x):
        return x[np.asarray(self.position_dims)]

    @property
    def state_dim(self) -> int:
        return len(self.state_names)


def box_signed_distance_inside(p, lo, hi):
    """Distance from p to the nearest wall of the box [lo, hi]: > 0 inside, < 0 outside.

    Inside the box this is the exact distance to the boundary; outside it is
    minus the largest coordinate violation (same sign and zero set as the
    signed distance, a lower bound on its magnitude).
    """
    lo = jnp.asarray(lo, p.dtype)
    hi = jnp.asarray(hi, p.dtype)
    return jnp.min(jnp.minimum(p - lo, hi - p))


class PursuitEvasionGame(System):
    """Evader (player I, control) against pursuer (player II, disturbance).

    A game with an arena offers the matchup protocol ``random``: uniform
    states of the sampling box with both players inside the arena and l > 0.
    """

    def __init__(
        self,
        evader: Agent,
        pursuer: Agent,
        *,
        name: str,
        capture_radius: float,
        horizon: float,
        arena: tuple[Sequence[float], Sequence[float]] | None = None,
    ):
        if not capture_radius > 0:
            raise ValueError(f"capture_radius must be > 0, got {capture_radius}")
        self.name = name
        self.evader = evader
        self.pursuer = pursuer
        self.capture_radius = float(capture_radius)
        if arena is not None:
            lo, hi = (np.asarray(a, np.float64) for a in arena)
            if lo.shape != hi.shape or lo.size != len(evader.position_dims) or np.any(lo >= hi):
                raise ValueError(f"arena must be (lo, hi) with lo < hi over the evader's position dims, got {arena}")
            arena = (lo, hi)
        self.arena = arena
        if arena is not None and not type(self).initial_state_protocols:
            self.initial_state_protocols = ("random",)
        ne = evader.state_dim
        self._ne = ne
        names = [f"{s}_e" for s in evader.state_names] + [f"{s}_p" for s in pursuer.state_names]
        angles = list(evader.angle_dims) + [ne + i for i in pursuer.angle_dims]
        box = Box(
            np.concatenate([evader.sampling_box.lo, pursuer.sampling_box.lo]),
            np.concatenate([evader.sampling_box.hi, pursuer.sampling_box.hi]),
        )
        self._setup(
            state_names=names,
            control_set=evader.input_set,
            disturbance_set=pursuer.input_set,
            sampling_box=box,
            horizon=horizon,
            angle_dims=angles,
        )

    def split(self, x):
        return x[: self._ne], x[self._ne :]

    def f(self, x):
        xe, xp = self.split(x)
        return jnp.concatenate([self.evader.f(xe), self.pursuer.f(xp)])

    def g(self, x):
        xe, xp = self.split(x)
        ge = self.evader.g(xe)
        return jnp.concatenate([ge, jnp.zeros((self.pursuer.state_dim, ge.shape[1]), x.dtype)])

    def w(self, x):
        xe, xp = self.split(x)
        gp = self.pursuer.g(xp)
        return jnp.concatenate([jnp.zeros((self.evader.state_dim, gp.shape[1]), x.dtype), gp])

    def capture_distance(self, xe, xp):
        """Signed distance to capture: ||p_e - p_p|| - capture_radius (smoothed at 0 separation)."""
        diff = self.evader.position(xe) - self.pursuer.position(xp)
        return jnp.sqrt(jnp.sum(diff**2) + 1e-12) - self.capture_radius

    def arena_distance(self, xe):
        if self.arena is None:
            return jnp.asarray(jnp.inf, xe.dtype)
        return box_signed_distance_inside(self.evader.position(xe), *self.arena)

    def boundary(self, x):
        xe, xp = self.split(x)
        capture = self.capture_distance(xe, xp)
        if self.arena is None:
            return capture
        return jnp.minimum(capture, self.arena_distance(xe))

    def initial_states(self, protocol: str, n: int, seed: int = 0, value=None, reduction_options=None):
        if protocol == "random" and self.arena is not None:
            return random_initial_states(self, n, seed)
        return super().initial_states(protocol, n, seed, value, reduction_options)

    def project(self, x):
        xe, xp = self.split(x)
        return jnp.concatenate([self.evader.project(xe), self.pursuer.project(xp)])

    near_wall = 0.5  # metres: the ``near_wall`` evaluation subset

    def evaluation_subsets(self, xs):
        """With an arena: ``near_wall``, the states whose evader is within ``near_wall`` m of a wall (or outside)."""
        if self.arena is None:
            return {}
        import jax

        d = np.asarray(jax.vmap(lambda x: self.arena_distance(self.split(x)[0]))(jnp.asarray(xs)))
        return {"near_wall": (d <= self.near_wall, f"evader within {self.near_wall:g} m of a wall")}


def random_initial_states(system: PursuitEvasionGame, n: int = 100, seed: int = 0, max_rounds: int = 100):
    """Uniform states of the sampling box with both players inside the arena and not captured (l > 0)."""
    import jax

    def draw(r):
        return np.asarray(system.sample_states(jax.random.fold_in(jax.random.PRNGKey(seed), r), 20 * n))

    def accept(x):
        return np.asarray(both_in_arena(system, x)) & (np.asarray(system.batch_boundary(jnp.asarray(x))) > 0)

    return rejection_sample(draw, accept, n, max_rounds, "initial states inside the arena")[0]


def both_in_arena(system: PursuitEvasionGame, xs):
    """(B,) bool: both players' positions inside the arena box (walls included); traceable under ``jax.jit``
    (a JAX array), so ``np.asarray`` it where a NumPy mask is needed."""
    import jax

    lo, hi = system.arena
    xe, xp = jax.vmap(system.split)(jnp.asarray(xs))
    pe = jax.vmap(system.evader.position)(xe)
    pp = jax.vmap(system.pursuer.position)(xp)
    return jnp.all((pe >= lo) & (pe <= hi) & (pp >= lo) & (pp <= hi), axis=1)
