"""Dubins-car pursuit-evasion (spec: shared/reference/systems.md section 1).

Units: metres, seconds, radians. Headings are wrapped to [-pi, pi).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from madr.sets import Box
from madr.systems.base import System, wrap_angle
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
    """

    def __init__(
        self,
        speed: float = 0.5,
        max_turn: float = 1.9,
        capture_radius: float = 0.36,
        horizon: float = 3.0,
        arena=ARENA,
        name: str | None = None,
    ):
        super().__init__(
            DubinsCar(speed, max_turn),
            DubinsCar(speed, max_turn),
            name=name or ("dubins6d" if arena is not None else "dubins6d_nowalls"),
            capture_radius=capture_radius,
            horizon=horizon,
            arena=arena,
        )
        self.speed = float(speed)
        self.max_turn = float(max_turn)


def dubins6d_nowalls(**kwargs) -> Dubins6D:
    kwargs.setdefault("arena", None)
    return Dubins6D(**kwargs)


class DubinsRelative3D(System):
    """Pursuer's pose in the evader's frame (evader at the origin facing +x).

    x_r' = -v + v cos psi + u y_r,  y_r' = v sin psi - u x_r,  psi' = d - u;
    l = sqrt(x_r^2 + y_r^2) - capture_radius. Exact for the wall-free game with
    equal speeds; ``relative_pose`` maps a 6D state to (x_r, y_r, psi).
    """

    name = "dubins_relative3d"

    def __init__(self, speed: float = 0.5, max_turn: float = 1.9, capture_radius: float = 0.36,
                 horizon: float = 3.0, extent: float = 4.0):
        if not speed > 0:
            raise ValueError(f"speed must be > 0 m/s, got {speed}")
        if not extent > capture_radius:
            raise ValueError(f"extent must exceed capture_radius, got {extent}")
        self.speed = float(speed)
        self.max_turn = float(max_turn)
        self.capture_radius = float(capture_radius)
        self._setup(
            state_names=("x_r", "y_r", "psi"),
            control_set=Box([-max_turn], [max_turn]),
            disturbance_set=Box([-max_turn], [max_turn]),
            sampling_box=Box([-extent, -extent, -np.pi], [extent, extent, np.pi]),
            horizon=horizon,
            angle_dims=(2,),
        )

    def f(self, x):
        v = self.speed
        return jnp.stack([-v + v * jnp.cos(x[2]), v * jnp.sin(x[2]), jnp.zeros_like(x[2])])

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
