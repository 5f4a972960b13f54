"""Systems: the ``System`` contract, the built-in games, and the open registry.

``make_system(spec, **params)`` builds a system from a name, an entry point
of the ``madr.systems`` group, or an import path ``package.module:factory``
(see ``madr.systems.registry``). ``SYSTEMS`` holds the built-in factories.
"""
from __future__ import annotations

from madr.systems.base import EvaluationSlice, Reduction, System, wrap_angle
from madr.systems.dubins import Dubins6D, DubinsCar, DubinsRelative3D, dubins6d_nowalls, relative_pose
from madr.systems.game import Agent, PursuitEvasionGame
from madr.systems.drones import Drone20D, NearHoverDrone
from madr.systems.quadrotor import Quadrotor13D, QuadrotorGoal13D, b3, quat_multiply, rotation_matrix
from madr.systems.simple import DoubleIntegrator2D, Integrator1D, Point2D
from madr.systems.reach import DubinsGoal3D, PlanarDoubleIntegrator4D, ReachIntegrator1D
from madr.systems import registry
from madr.systems.registry import (
    BUILTIN as SYSTEMS, SystemSpecError, check_system_params, known_names, make_system, register_system,
    resolve_factory, system_parameters,
)
from madr.systems.provenance import fingerprint, game_difference

SYSTEMS.update({
    "dubins6d": Dubins6D,
    "dubins6d_nowalls": dubins6d_nowalls,
    "dubins_relative3d": DubinsRelative3D,
    "integrator1d": Integrator1D,
    "point2d": Point2D,
    "double_integrator2d": DoubleIntegrator2D,
    "quadrotor13d": Quadrotor13D,
    "drone20d": Drone20D,
    "quadrotor13d_goal": QuadrotorGoal13D,
    "reach_integrator1d": ReachIntegrator1D,
    "dubins_goal3d": DubinsGoal3D,
    "double_integrator_goal4d": PlanarDoubleIntegrator4D,
})


__all__ = [
    "Agent", "DoubleIntegrator2D", "Drone20D", "DubinsGoal3D", "PlanarDoubleIntegrator4D", "QuadrotorGoal13D",
    "ReachIntegrator1D", "EvaluationSlice", "NearHoverDrone", "Quadrotor13D", "Reduction",
    "b3", "quat_multiply", "rotation_matrix", "Dubins6D", "DubinsCar", "DubinsRelative3D", "Integrator1D",
    "Point2D", "PursuitEvasionGame", "SYSTEMS", "System", "SystemSpecError", "check_system_params",
    "dubins6d_nowalls", "fingerprint", "game_difference", "known_names", "make_system", "register_system",
    "registry", "relative_pose", "resolve_factory", "system_parameters", "wrap_angle",
]
