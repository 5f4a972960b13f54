"""madr: MPC-guided adversarial DeepReach for two-player zero-sum HJI reachability.

The public API, imported on first use (``import madr`` stays light, so the command line can install its
signal handlers before JAX loads)::

    from madr import System, Box, Ball, make_system, train, load_value, solve_grid, solve_game, certify, simulate
    from madr.refine import Refinement, refine     # the module madr.refine holds the function refine
"""

__version__ = "0.1.0"

_API = {
    "System": "madr.systems.base", "Reduction": "madr.systems.base", "make_system": "madr.systems",
    "register_system": "madr.systems", "Box": "madr.sets", "Ball": "madr.sets",
    "RunConfig": "madr.training.config", "load_preset": "madr.training.config", "train": "madr.training.run",
    "load_value": "madr.training.run", "GridSolution": "madr.grid", "solve_grid": "madr.grid", "solve_game": "madr.grid",
    "certify": "madr.evaluate.verify", "Refinement": "madr.refine",
    "simulate": "madr.simulate", "least_restrictive": "madr.filters", "minimal_change": "madr.filters",
}
__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        import importlib

        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'madr' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
