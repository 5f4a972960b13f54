"""Dubins-car pursuit-evasion (the paper's 6D Dubins benchmark; the model is written out below).

Units: metres, seconds, radians. Headings are wrapped to [-pi, pi).
"""
from __future__ import annotations

import inspect

import jax.numpy as jnp
import numpy as np

from madr.sets import Box
from madr.batching import rejection_sample
from madr.systems.base import EvaluationSlice, Reduction, SlicePanel, System, wrap_angle
from madr.systems.game import Agent, PursuitEvasionGame

ARENA = ((-3.0, -2.0), (3.0, 2.0))


class DubinsCar(Agent):
    """x' = v cos th, y' = v sin th, th' = turn rate in [-max_turn, max_turn]."""

    def __init__(self, speed: float = 0.5, max_turn: float = 1.9, x_range=(-3.5, 3.5), y_range=(-2.5, 2.5)):
        if not speed > 0:
            raise ValueError(f"speed must be > 0 m/s, got {speed}")
        if not max_turn > 0:
            raise ValueError(f"max_turn must be > 0 rad/s, got {max_turn}")
        self.speed = float(speed)
        self.max_turn = float(max_turn)
        self.state_names = ("x", "y", "th")
        self.input_set = Box([-max_turn], [max_turn])
        self.sampling_box = Box([x_range[0], y_range[0], -np.pi], [x_range[1], y_range[1], np.pi])
        self.angle_dims = (2,)
        self.position_dims = (0, 1)

    def f(self, x):
        return jnp.stack([self.speed * jnp.cos(x[2]), self.speed * jnp.sin(x[2]), jnp.zeros_like(x[2])])

    def g(self, x):
        return jnp.array([[0.0], [0.0], [1.0]], x.dtype)


class Dubins6D(PursuitEvasionGame):
    """x = [x_e, y_e, th_e, x_p, y_p, th_p]; u = evader turn rate, d = pursuer turn rate.

    l(x) = min(||p_e - p_p|| - capture_radius, evader's distance to the arena walls).
    ``arena=None`` gives the wall-free game (exactly reducible to ``dubins_relative3d``).
    ``speed`` and ``max_turn`` set both cars; ``evader_speed``, ``pursuer_speed``,
    ``evader_max_turn`` and ``pursuer_max_turn`` override them per player (m/s, rad/s).

    Hooks: ``reduction(extent=4.0)`` (the relative game, exact without walls),
    ``evaluation_slice`` (the paper's slice), matchup protocols ``near``
    (0 < V_DP < 0.1), ``far`` (cars >= 3 m apart) and ``random``.
    """

    initial_state_protocols = ("near", "far", "random")

    def __init__(
        self,
        speed: float = 0.5,
        max_turn: float = 1.9,
        capture_radius: float = 0.36,
        horizon: float = 3.0,
        arena=ARENA,
        name: str | None = None,
        evader_speed: float | None = None,
        pursuer_speed: float | None = None,
        evader_max_turn: float | None = None,
        pursuer_max_turn: float | None = None,
    ):
        ve, vp = _either(evader_speed, speed), _either(pursuer_speed, speed)
        we, wp = _either(evader_max_turn, max_turn), _either(pursuer_max_turn, max_turn)
        super().__init__(
            DubinsCar(ve, we),
            DubinsCar(vp, wp),
            name=name or ("dubins6d" if arena is not None else "dubins6d_nowalls"),
            capture_radius=capture_radius,
            horizon=horizon,
            arena=arena,
        )
        self.speed = float(speed)
        self.max_turn = float(max_turn)
        self.evader_speed, self.pursuer_speed = float(ve), float(vp)
        self.evader_max_turn, self.pursuer_max_turn = float(we), float(wp)

    # ----- hooks -------------------------------------------------------------------
    def reduction_options(self) -> tuple[str, ...]:
        return ("extent",)

    def reduction(self, extent: float = 4.0, **options) -> Reduction:
        """The pursuer's pose in the evader's frame over [-extent, extent]^2 x [-pi, pi) (exact without walls)."""
        if options:
            raise ValueError(f"unknown reduction option(s) {sorted(options)} for {self.name} (allowed: extent)")
        rel = DubinsRelative3D(capture_radius=self.capture_radius, horizon=self.horizon, extent=extent,
                               evader_speed=self.evader_speed, pursuer_speed=self.pursuer_speed,
                               evader_max_turn=self.evader_max_turn, pursuer_max_turn=self.pursuer_max_turn)
        note = "walls ignored: the relative game is wall-free" if self.arena is not None else "exact"
        return Reduction(rel, relative_pose, note, exact=self.arena is None)

    def evaluation_slice(self, n_xy: int = 121, n_psi: int = 72, evader_heading: float = 0.0, extent: float = 1.5,
                         **_) -> EvaluationSlice:
        """The paper's slice: evader at the origin (the arena centre), pursuer over a relative-pose lattice."""
        x6, _ = dubins_slice_states(n_xy, n_psi, extent, evader_heading)
        return EvaluationSlice(x6, f"dubins slice: evader at arena centre, x_r, y_r in [-{extent:g}, {extent:g}], "
                                   f"psi all", [n_xy, n_xy, n_psi], {"evader_heading": evader_heading})

    def brt_panels(self, n: int = 161, headings=(0.0, np.pi / 2, np.pi, -np.pi / 2), extent: float = 1.5):
        """One panel per relative heading psi over the slice's relative positions (evader heading 0)."""
        xr = cell_centres(extent, n)
        panels = []
        for psi in headings:
            x6, _ = dubins_slice_states(n, 1, extent=extent)
            x6[:, 5] = psi  # evader heading 0, so the pursuer's heading is the relative heading
            panels.append(SlicePanel(f"psi = {np.degrees(psi):.0f} deg", x6, xr, xr,
                                     "x_r (m), pursuer ahead of evader", "y_r (m)"))
        return panels

    def initial_states(self, protocol: str, n: int, seed: int = 0, value=None, reduction_options=None):
        if protocol == "near":
            if value is None:
                raise ValueError("initial states 'near' (0 < V_DP < 0.1) need a grid value")
            rel_box = self.reduction(**(reduction_options or {})).system.sampling_box
            return near_initial_states(self, value, rel_box, n, seed)
        if protocol == "far":
            return far_initial_states(self, n, seed)
        return super().initial_states(protocol, n, seed, value, reduction_options)


def _either(value, default):
    return default if value is None else value


def dubins6d_nowalls(**kwargs) -> Dubins6D:
    kwargs.setdefault("arena", None)
    return Dubins6D(**kwargs)


# dubins6d_nowalls passes ``**kwargs`` on to Dubins6D: its parameters are Dubins6D's, less the arena.
dubins6d_nowalls.system_parameters = tuple(
    p for p in inspect.signature(Dubins6D.__init__).parameters if p not in ("self", "name", "arena"))


class DubinsRelative3D(System):
    """Pursuer's pose in the evader's frame (evader at the origin facing +x).

    x_r' = -v_e + v_p cos psi + u y_r,  y_r' = v_p sin psi - u x_r,  psi' = d - u,
    u in [-w_e, w_e] (evader turn rate), d in [-w_p, w_p] (pursuer turn rate);
    l = sqrt(x_r^2 + y_r^2) - capture_radius. Exact for the wall-free game,
    equal or unequal players; ``relative_pose`` maps a 6D state to (x_r, y_r, psi).
    """

    name = "dubins_relative3d"

    def __init__(self, speed: float = 0.5, max_turn: float = 1.9, capture_radius: float = 0.36,
                 horizon: float = 3.0, extent: float = 4.0, evader_speed: float | None = None,
                 pursuer_speed: float | None = None, evader_max_turn: float | None = None,
                 pursuer_max_turn: float | None = None):
        ve, vp = _either(evader_speed, speed), _either(pursuer_speed, speed)
        we, wp = _either(evader_max_turn, max_turn), _either(pursuer_max_turn, max_turn)
        for label, v in (("evader_speed", ve), ("pursuer_speed", vp), ("evader_max_turn", we),
                         ("pursuer_max_turn", wp)):
            if not v > 0:
                raise ValueError(f"{label} must be > 0, got {v}")
        if not extent > capture_radius:
            raise ValueError(f"extent must exceed capture_radius, got {extent}")
        self.speed = float(speed)
        self.max_turn = float(max_turn)
        self.evader_speed, self.pursuer_speed = float(ve), float(vp)
        self.capture_radius = float(capture_radius)
        self._setup(
            state_names=("x_r", "y_r", "psi"),
            control_set=Box([-we], [we]),
            disturbance_set=Box([-wp], [wp]),
            sampling_box=Box([-extent, -extent, -np.pi], [extent, extent, np.pi]),
            horizon=horizon,
            angle_dims=(2,),
        )

    def f(self, x):
        ve, vp = self.evader_speed, self.pursuer_speed
        return jnp.stack([-ve + vp * jnp.cos(x[2]), vp * jnp.sin(x[2]), jnp.zeros_like(x[2])])

    def g(self, x):
        return jnp.stack([x[1], -x[0], -jnp.ones_like(x[0])])[:, None]

    def w(self, x):
        return jnp.array([[0.0], [0.0], [1.0]], x.dtype)

    def boundary(self, x):
        return jnp.sqrt(x[0] ** 2 + x[1] ** 2 + 1e-12) - self.capture_radius


def relative_pose(x6):
    """(x_r, y_r, psi): pursuer position and heading in the evader's body frame."""
    dx, dy = x6[3] - x6[0], x6[4] - x6[1]
    c, s = jnp.cos(x6[2]), jnp.sin(x6[2])
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(x6[5] - x6[2])])


def cell_centres(extent: float, n: int) -> np.ndarray:
    """The centres of ``n`` equal cells tiling [-extent, extent]."""
    return -extent + (np.arange(n) + 0.5) * (2.0 * extent / n)


def dubins_slice_states(n_xy: int = 121, n_psi: int = 72, extent: float = 1.5, evader_heading: float = 0.0,
                        evader_position=(0.0, 0.0)):
    """6D states of the paper's slice and their relative poses, shapes (n_xy^2 n_psi, 6) and (.., 3).

    The lattice is cell-centred (``cell_centres``) in x_r, y_r and periodic in psi, so every point stands
    for the same area and a count of points is an unbiased estimate of an area fraction (a lattice with
    points on both edges, ``linspace``, gives the edges' half-cells full weight).
    """
    xr = cell_centres(extent, n_xy)
    psi = np.linspace(-np.pi, np.pi, n_psi, endpoint=False)
    X, Y, P = np.meshgrid(xr, xr, psi, indexing="ij")
    rel = np.stack([X.ravel(), Y.ravel(), P.ravel()], -1)
    c, s = np.cos(evader_heading), np.sin(evader_heading)
    ex, ey = evader_position
    x6 = np.empty((rel.shape[0], 6))
    x6[:, 0], x6[:, 1], x6[:, 2] = ex, ey, evader_heading
    x6[:, 3] = ex + c * rel[:, 0] - s * rel[:, 1]
    x6[:, 4] = ey + s * rel[:, 0] + c * rel[:, 1]
    x6[:, 5] = np.mod(evader_heading + rel[:, 2] + np.pi, 2 * np.pi) - np.pi
    return x6.astype(np.float32), rel.astype(np.float32)


def near_initial_states(system: Dubins6D, value, rel_box: Box, n: int = 100, seed: int = 0, band=(0.0, 0.1),
                        max_tries: int = 200) -> np.ndarray:
    """States with band[0] < V(x) < band[1]: evader uniform in the arena (uniform heading), pursuer at a
    relative pose drawn uniformly over ``rel_box``'s positions, rejected if outside the arena or captured."""
    rng = np.random.default_rng(seed)
    (lo, hi) = system.arena
    rel_lo, rel_hi = np.asarray(rel_box.lo[:2]), np.asarray(rel_box.hi[:2])

    def draw(_):
        m = 20 * n
        e = np.column_stack([rng.uniform(lo[0], hi[0], m), rng.uniform(lo[1], hi[1], m), rng.uniform(-np.pi, np.pi, m)])
        r = np.column_stack([rng.uniform(rel_lo[0], rel_hi[0], m), rng.uniform(rel_lo[1], rel_hi[1], m),
                             rng.uniform(-np.pi, np.pi, m)])
        c, s = np.cos(e[:, 2]), np.sin(e[:, 2])
        p = np.column_stack([e[:, 0] + c * r[:, 0] - s * r[:, 1], e[:, 1] + s * r[:, 0] + c * r[:, 1],
                             np.mod(e[:, 2] + r[:, 2] + np.pi, 2 * np.pi) - np.pi])
        return np.concatenate([e, p], axis=1).astype(np.float32)

    def accept(x):
        inside = np.all((x[:, 3:5] >= lo) & (x[:, 3:5] <= hi), axis=1)
        v = np.asarray(value(x))
        return inside & (v > band[0]) & (v < band[1]) & (np.asarray(system.batch_boundary(jnp.asarray(x))) > 0)

    return rejection_sample(draw, accept, n, max_tries, f"initial states with V_DP in {band}")[0]


def far_initial_states(system: Dubins6D, n: int = 5, seed: int = 0, min_distance: float = 3.0) -> np.ndarray:
    """Both cars uniform in the arena with uniform headings, at least ``min_distance`` apart."""
    rng = np.random.default_rng(seed)
    (lo, hi) = system.arena
    found = []
    while len(found) < n:
        e = np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]
        p = np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]
        if np.linalg.norm(e[:2] - p[:2]) >= min_distance:
            found.append(np.r_[e, p])
    return np.asarray(found, np.float32)
