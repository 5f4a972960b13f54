"""Control-and-disturbance-affine systems.

Conventions (see ``docs/conventions.md``):

* dynamics ``dx/dt = f(x) + g(x) u + w(x) d``;
* ``u`` (player I, the controller / evader) **maximises** the value,
  ``d`` (player II, the disturbance / pursuer) **minimises** it;
* ``boundary(x) = l(x)``, with the failure set ``{l <= 0}``;
* optionally ``target(x) = g(x)``, with the target set ``{g <= 0}`` (reach and
  reach-avoid games, ``madr.objectives``);
* ``hamiltonian(x, p) = max_u min_d p . (f + g u + w d)``, with ``p = grad_x V``.

Every method acts on a single state ``x`` of shape ``(n,)``; batch with
``jax.vmap`` (the ``batch_*`` helpers do so). The Hamiltonian and the optimal
inputs are derived here once from the input sets; concrete systems only
provide ``f``, ``g``, ``w`` and ``boundary``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from madr.sets import Box, InputSet


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return jnp.mod(a + jnp.pi, 2.0 * jnp.pi) - jnp.pi


@dataclass(frozen=True)
class Reduction:
    """An exact map of a system onto a lower-dimensional one: ``V_full(x, tau) = V_reduced(lift(x), tau)``.

    ``lift`` maps one full state (n,) to one reduced state; ``note`` says what
    the reduction leaves out (printed by ``madr grid``); ``exact``: whether the
    reduced value *is* the full value (``False`` where the reduction leaves part
    of the game out, e.g. walls), so that a grid of it is whole-box truth.
    """

    system: "System"
    lift: Callable
    note: str = ""
    exact: bool = True


@dataclass(frozen=True)
class EvaluationSlice:
    """States on which a learned value is compared with ground truth, each with equal weight."""

    states: np.ndarray
    description: str
    resolution: list
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SlicePanel:
    """A 2D figure panel: ``states`` (len(xs) * len(ys), n) on the lattice ``xs`` x ``ys`` (ij order)."""

    title: str
    states: np.ndarray
    xs: np.ndarray
    ys: np.ndarray
    xlabel: str
    ylabel: str


class System:
    """Base class; subclasses set the attributes in ``__init__`` via ``_setup``.

    Besides ``f``, ``g``, ``w`` and ``boundary``, a system may declare hooks
    that evaluation uses instead of knowing systems by name (all optional):
    ``reduction(**options)`` (an exact lower-dimensional game for the grid),
    ``evaluation_slice(**resolution)`` (where to compare with the grid),
    ``initial_state_protocols`` / ``initial_states(...)`` (matchup starts) and
    ``evaluation_subsets(xs)`` (extra safe-rate subsets). See ``docs/custom_system.md``.
    """

    name: str = "system"
    state_names: tuple[str, ...]
    control_set: InputSet
    disturbance_set: InputSet
    sampling_box: Box
    horizon: float
    angle_dims: tuple[int, ...]

    def _setup(
        self,
        *,
        state_names: Sequence[str],
        control_set: InputSet,
        disturbance_set: InputSet,
        sampling_box: Box,
        horizon: float,
        angle_dims: Sequence[int] = (),
    ) -> None:
        self.state_names = tuple(state_names)
        n = len(self.state_names)
        if sampling_box.dim != n:
            raise ValueError(f"{self.name}: sampling_box has {sampling_box.dim} dims, state has {n}")
        if not (isinstance(horizon, (int, float)) and horizon > 0 and math.isfinite(horizon)):
            raise ValueError(f"{self.name}: horizon must be a positive number of seconds, got {horizon!r}")
        for i in angle_dims:
            if not 0 <= i < n:
                raise ValueError(f"{self.name}: angle dim {i} outside 0..{n - 1}")
        self.control_set = control_set
        self.disturbance_set = disturbance_set
        self.sampling_box = sampling_box
        self.horizon = float(horizon)
        self.angle_dims = tuple(int(i) for i in angle_dims)
        mask = np.zeros(n, bool)
        mask[list(self.angle_dims)] = True
        self._angle_mask = mask

    # ----- sizes -------------------------------------------------------------
    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def control_dim(self) -> int:
        return self.control_set.dim

    @property
    def disturbance_dim(self) -> int:
        return self.disturbance_set.dim

    # ----- to be provided by subclasses ---------------------------------------
    def f(self, x):
        """Drift, shape (n,)."""
        raise NotImplementedError

    def g(self, x):
        """Control matrix, shape (n, m_u)."""
        raise NotImplementedError

    def w(self, x):
        """Disturbance matrix, shape (n, m_d)."""
        raise NotImplementedError

    def boundary(self, x):
        """l(x): positive outside the failure set, <= 0 inside it."""
        raise NotImplementedError

    def target(self, x):
        """g(x): <= 0 inside the target set, positive outside it. Only systems for reach and reach-avoid games
        define it (``has_target``)."""
        raise NotImplementedError(f"{self.name} declares no target g(x)")

    @property
    def has_target(self) -> bool:
        """Whether the system defines ``target`` (a reach or reach-avoid objective needs it)."""
        return type(self).target is not System.target

    # ----- derived once -------------------------------------------------------
    def dynamics(self, x, u, d):
        """dx/dt = f(x) + g(x) u + w(x) d."""
        return self.f(x) + self.g(x) @ u + self.w(x) @ d

    def optimal_control(self, x, p):
        """u* = argmax_u p . g(x) u."""
        return self.control_set.extreme_point(self.g(x).T @ p)

    def optimal_disturbance(self, x, p):
        """d* = argmin_d p . w(x) d."""
        return self.disturbance_set.extreme_point(-(self.w(x).T @ p))

    def hamiltonian(self, x, p):
        """H(x, p) = max_u min_d p . (f + g u + w d) (separable: the dynamics are input-affine)."""
        return (
            p @ self.f(x)
            + self.control_set.support(self.g(x).T @ p)
            - self.disturbance_set.support(-(self.w(x).T @ p))
        )

    def project(self, x):
        """Map a state back onto the state manifold (default: wrap angles to [-pi, pi))."""
        if not self.angle_dims:
            return x
        return jnp.where(self._angle_mask, wrap_angle(x), x)

    def in_domain(self, xs, atol: float = 1e-6):
        """Whether states (..., n) lie in the sampling box, the domain a learned value was trained on (an angle
        dim, periodic, is always inside). Outside it a network's value and gradient are extrapolation."""
        xs = jnp.asarray(xs)
        centre = jnp.asarray(self.sampling_box.center, xs.dtype)
        return self.sampling_box.contains(jnp.where(self._angle_mask, centre, xs), atol)

    # ----- network input ------------------------------------------------------
    @property
    def encoding_dim(self) -> int:
        return self.state_dim + len(self.angle_dims)

    def encode(self, x):
        """Network input: linear dims scaled to [-1, 1] over the sampling box; angles as (sin, cos)."""
        mask = self._angle_mask
        lin = np.flatnonzero(~mask)
        ang = np.flatnonzero(mask)
        center = jnp.asarray(self.sampling_box.center[lin], x.dtype)
        half = jnp.asarray(np.maximum(self.sampling_box.half_width[lin], 1e-12), x.dtype)
        parts = [(x[lin] - center) / half]
        if ang.size:
            parts += [jnp.sin(x[ang]), jnp.cos(x[ang])]
        return jnp.concatenate(parts)

    # ----- sampling -----------------------------------------------------------
    def sample_states(self, key, n: int, dtype=jnp.float32):
        """Uniform states in the sampling box, projected onto the manifold, shape (n, state_dim)."""
        return jax.vmap(self.project)(self.sampling_box.sample(key, (n,), dtype))

    # ----- batched helpers ----------------------------------------------------
    def batch_boundary(self, xs):
        return jax.vmap(self.boundary)(xs)

    def batch_target(self, xs):
        return jax.vmap(self.target)(xs)

    def batch_finite(self, xs):
        """(B,) bool: whether ``l``, ``f``, ``g``, ``w`` (and the target, where there is one) are all finite at each
        state of ``xs`` (B, n)."""
        target = (lambda x: self.target(x)[None]) if self.has_target else (lambda x: x[:0])
        rows = jax.vmap(lambda x: jnp.concatenate([self.boundary(x)[None], target(x), self.f(x),
                                                   self.g(x).ravel(), self.w(x).ravel()]))(xs)
        return jnp.all(jnp.isfinite(rows), axis=1)

    def batch_hamiltonian(self, xs, ps):
        return jax.vmap(self.hamiltonian)(xs, ps)

    def batch_dynamics(self, xs, us, ds):
        return jax.vmap(self.dynamics)(xs, us, ds)

    # ----- hooks for evaluation (override where they apply) ---------------------
    #: matchup initial-state protocols this system offers; the first is the default
    initial_state_protocols: tuple[str, ...] = ()

    def reduction(self, **options) -> Reduction | None:
        """An exact reduction for grid ground truth (``madr grid`` solves the reduced system), or None."""
        if options:
            raise ValueError(f"{self.name} has no reduction; options {sorted(options)} do not apply")
        return None

    def reduction_options(self) -> tuple[str, ...]:
        """Names ``reduction(**options)`` accepts (``madr grid --param`` keys that are not system parameters)."""
        return ()

    def evaluation_slice(self, **resolution) -> EvaluationSlice | None:
        """States for the BRT comparison with a grid; None: uniform samples of the sampling box."""
        return None

    def brt_panels(self, n: int = 161) -> list[SlicePanel] | None:
        """2D panels for BRT figures; default: the whole box of a 2D system, None for higher dimensions."""
        if self.state_dim != 2:
            return None
        a0 = np.linspace(self.sampling_box.lo[0], self.sampling_box.hi[0], n)
        a1 = np.linspace(self.sampling_box.lo[1], self.sampling_box.hi[1], n)
        X, Y = np.meshgrid(a0, a1, indexing="ij")
        xs = np.stack([X.ravel(), Y.ravel()], -1).astype(np.float32)
        return [SlicePanel(self.name, xs, a0, a1, self.state_names[0], self.state_names[1])]

    def initial_states(self, protocol: str, n: int, seed: int = 0, value: Callable | None = None,
                       reduction_options: dict | None = None) -> np.ndarray:
        """``n`` matchup start states by ``protocol`` (one of ``initial_state_protocols``).

        ``value`` is the ground-truth value of full states (B, n) -> (B,) where a
        protocol needs one; ``reduction_options`` those the grid was solved with.
        """
        raise ValueError(f"{self.name} defines no matchup initial states (protocols: "
                         f"{', '.join(self.initial_state_protocols) or 'none'})")

    def evaluation_subsets(self, xs) -> dict[str, tuple[np.ndarray, str]]:
        """Extra subsets of start states for safe-rate reports: name -> (mask over xs, description)."""
        return {}

    def describe(self) -> str:
        return (
            f"{self.name}: {self.state_dim}D state, {self.control_dim}D control {self.control_set}, "
            f"{self.disturbance_dim}D disturbance {self.disturbance_set}, horizon {self.horizon:g} s"
        )

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"
