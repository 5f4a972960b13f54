"""System registry: ``make_system(name, **params)`` and ``SYSTEMS``."""
from __future__ import annotations

import inspect
from typing import Callable

from madr.systems.base import System, wrap_angle
from madr.systems.dubins import Dubins6D, DubinsCar, DubinsRelative3D, dubins6d_nowalls, relative_pose
from madr.systems.game import Agent, PursuitEvasionGame
from madr.systems.drones import Drone20D, NearHoverDrone
from madr.systems.quadrotor import Quadrotor13D, b3, quat_multiply, rotation_matrix
from madr.systems.simple import DoubleIntegrator2D, Integrator1D, Point2D

SYSTEMS: dict[str, Callable[..., System]] = {
    "dubins6d": Dubins6D,
    "dubins6d_nowalls": dubins6d_nowalls,
    "dubins_relative3d": DubinsRelative3D,
    "integrator1d": Integrator1D,
    "point2d": Point2D,
    "double_integrator2d": DoubleIntegrator2D,
    "quadrotor13d": Quadrotor13D,
    "drone20d": Drone20D,
}


def system_parameters(name: str) -> list[str]:
    factory = SYSTEMS[name]
    target = factory.__init__ if inspect.isclass(factory) else factory
    params = [p for p in inspect.signature(target).parameters if p not in ("self", "kwargs", "name", "drone_params")]
    if name == "drone20d":
        params += [p for p in inspect.signature(NearHoverDrone.__init__).parameters if p != "self"]
    if name == "dubins6d_nowalls":
        params = [p for p in inspect.signature(Dubins6D.__init__).parameters if p not in ("self", "name", "arena")]
    return params


def make_system(name: str, **params) -> System:
    """Build a registered system; unknown names or parameters raise ValueError naming the allowed ones."""
    if name not in SYSTEMS:
        raise ValueError(f"unknown system {name!r} (allowed: {', '.join(sorted(SYSTEMS))})")
    allowed = system_parameters(name)
    for key in params:
        if key not in allowed:
            raise ValueError(f"unknown parameter {key!r} for system {name} (allowed: {', '.join(allowed)})")
    return SYSTEMS[name](**params)


__all__ = [
    "Agent", "DoubleIntegrator2D", "Drone20D", "NearHoverDrone", "Quadrotor13D", "b3", "quat_multiply",
    "rotation_matrix", "Dubins6D", "DubinsCar", "DubinsRelative3D", "Integrator1D",
    "Point2D", "PursuitEvasionGame", "SYSTEMS", "System", "dubins6d_nowalls", "make_system",
    "relative_pose", "system_parameters", "wrap_angle",
]
