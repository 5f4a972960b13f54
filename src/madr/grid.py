"""Grid dynamic programming ground truth through hj_reachability.

``solve_grid`` takes any madr ``System`` (the same ``f``, ``g``, ``w``, sets and
``boundary``; no second definition of the dynamics) and solves the HJI
variational inequality on a grid over the system's sampling box, angle
dimensions periodic. Time: hj_reachability integrates from ``t = 0`` to
negative times; we store values by time-to-go ``tau = -t``, so
``values[k]`` is ``V(., taus[k])`` and ``values[0] = l``.

Objectives (``madr.objectives``), as value postprocessors after every time
step, ``V <- backward(l, h, V)``: avoid ``V <- min(V, l)`` (running minimum of
l), follow ``V <- max(V, l)``, reach ``V <- max(V, h)`` with ``h = -g`` the
target margin, reach-avoid ``V <- min(l, max(h, V))``; ``values[0]`` is the
terminal value ``backward(l, h, neutral)``.
Control maximises and disturbance minimises (``control_mode="max"``,
``disturbance_mode="min"``), matching ``System.hamiltonian``.

``solve_to_file`` solves a system spec's game within a memory and time budget and saves it; its errors are
``ValueError``s whose message starts with the parameter at fault (``points 21: ...``). Its ``bounds`` widen the
grid's domain beyond the sampling box on named state dimensions (``grid_domain``): where play from the box
leaves it (a speed the box bounds but the dynamics do not), a grid on the box alone clamps its states at the
edge and its value there is not the game's.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import hj_reachability as hj
import jax
import jax.numpy as jnp
import numpy as np

from madr.objectives import OBJECTIVES, check_objective_for_system
from madr.sets import Ball, Box
from madr.systems.base import System

MAX_GRID_DIMS = 4
ACCURACIES = ("low", "medium", "high", "very_high")


def _hj_set(s):
    if isinstance(s, Box):
        return hj.sets.Box(jnp.asarray(s.lo, jnp.float32), jnp.asarray(s.hi, jnp.float32))
    if isinstance(s, Ball):
        return hj.sets.Ball(jnp.asarray(s.center, jnp.float32), s.radius)
    raise TypeError(f"no grid counterpart for input set {s!r}")


class GridDynamics(hj.dynamics.ControlAndDisturbanceAffineDynamics):
    """hj_reachability view of a madr System (time-invariant)."""

    def __init__(self, system: System):
        self.system = system
        super().__init__("max", "min", _hj_set(system.control_set), _hj_set(system.disturbance_set))

    def open_loop_dynamics(self, state, time):
        return self.system.f(state)

    def control_jacobian(self, state, time):
        return self.system.g(state)

    def disturbance_jacobian(self, state, time):
        return self.system.w(state)


@dataclass
class GridSolution:
    """Values on a grid: ``values[k, i0, i1, ...] = V(axes[0][i0], ..., tau=taus[k])``."""

    system_name: str
    axes: list[np.ndarray]
    taus: np.ndarray
    values: np.ndarray
    periodic: tuple[int, ...]
    objective: str = "avoid"
    settings: dict = field(default_factory=dict)

    def _grid(self) -> hj.Grid:
        lo = np.array([a[0] for a in self.axes])
        hi = np.array([a[-1] + (a[1] - a[0]) if i in self.periodic else a[-1] for i, a in enumerate(self.axes)])
        domain = hj.sets.Box(jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32))
        return hj.Grid.from_lattice_parameters_and_boundary_conditions(
            domain, tuple(len(a) for a in self.axes), periodic_dims=self.periodic)

    def tau_index(self, tau: float) -> int:
        """The index of the stored time-to-go ``tau`` (``ValueError`` if it is not stored, to 1e-6 s)."""
        k = int(np.argmin(np.abs(self.taus - tau)))
        if abs(self.taus[k] - tau) > 1e-6:
            raise ValueError(f"tau={tau} not stored in the grid (stored: {np.round(self.taus, 4).tolist()})")
        return k

    def inside(self, states) -> np.ndarray:
        """(B,) bool: whether each state (B, n) of this grid's own dimensions lies inside its domain on the
        non-periodic axes (outside, ``interpolate`` clamps to the edge and is not the value)."""
        states = np.asarray(states)
        lo = np.array([a[0] for a in self.axes])
        hi = np.array([a[-1] for a in self.axes])
        free = np.ones(len(self.axes), bool)
        free[list(self.periodic)] = False
        return ~np.any(((states < lo - 1e-6) | (states > hi + 1e-6)) & free, axis=1)

    def interpolate(self, states, tau_index: int = -1):
        """Multilinear interpolation of ``V(., taus[tau_index])`` at states (B, n); periodic in angle dims.

        States outside the grid's non-periodic range are clamped to its edge.
        """
        return self.interpolate_values(jnp.asarray(self.values[tau_index]), states)

    def interpolate_values(self, vals, states):
        """``interpolate`` for one time slice ``vals`` of this grid's shape (traceable: ``vals`` may be chosen
        inside ``jit``, e.g. ``jnp.asarray(values)[k]`` with a traced ``k``)."""
        grid = self._grid()
        lo = np.array([a[0] for a in self.axes])
        hi = np.array([a[-1] for a in self.axes])
        per = np.zeros(len(self.axes), bool)
        per[list(self.periodic)] = True
        states = jnp.asarray(states, jnp.float32)
        clamped = jnp.where(per, states, jnp.clip(states, lo, hi))
        return jax.vmap(lambda x: grid.interpolate(vals, x))(clamped)

    def save(self, path: str | Path) -> None:
        from madr.files import atomic_write

        arrays = {f"axis_{i}": a for i, a in enumerate(self.axes)}
        arrays.update(taus=self.taus, values=self.values)
        header = {"system": self.system_name, "periodic": list(self.periodic), "objective": self.objective,
                  "settings": self.settings}
        arrays["header"] = np.asarray(json.dumps(header))
        atomic_write(Path(path), lambda fh: np.savez_compressed(fh, **arrays))

    @classmethod
    def load(cls, path: str | Path, allow_unrecorded: bool = False, warn=None) -> "GridSolution":
        """Read a ``madr grid`` file; ``ValueError`` (one line) for a missing, truncated or foreign file, for
        values that are not finite numbers, and for a grid that does not record its game
        (``settings["game"]``), unless ``allow_unrecorded`` (files written before madr recorded it; then
        ``warn``, default ``warnings.warn``, says that only the system name can be checked). Reading runs
        no code: nothing the file names is imported."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"grid file {path} does not exist (make one with `madr grid SYSTEM --out FILE.npz`)")
        try:
            with np.load(path, allow_pickle=False) as d:
                header = json.loads(str(d["header"]))
                n_axes = sum(1 for k in d.files if k.startswith("axis_"))
                axes = [np.array(d[f"axis_{i}"]) for i in range(n_axes)]
                sol = cls(str(header["system"]), axes, np.array(d["taus"]), np.array(d["values"]),
                          tuple(int(i) for i in header["periodic"]), str(header["objective"]),
                          dict(header["settings"]))
        except Exception as exc:  # not an npz, truncated, or an npz of something else
            raise ValueError(f"{path} is not a readable madr grid file ({type(exc).__name__}: "
                             f"{(str(exc).splitlines() or [''])[0][:100]})") from None
        arrays = {"values": sol.values, "taus": sol.taus, **{f"axis_{i}": a for i, a in enumerate(axes)}}
        for name, a in arrays.items():
            if a.dtype.kind not in "fiu":
                raise ValueError(f"{path}: {name} must hold numbers, got dtype {a.dtype}")
        if sol.values.shape != (len(sol.taus), *(len(a) for a in axes)):
            raise ValueError(f"{path} is not a consistent madr grid file (values {sol.values.shape}, "
                             f"axes {[len(a) for a in axes]}, {len(sol.taus)} times)")
        for name, a in arrays.items():
            bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
            if bad:
                raise ValueError(f"{path}: {bad:,} of {np.size(a):,} entries of {name} are not finite (NaN or "
                                 f"inf); a grid with non-finite values is no ground truth")
        if sol.objective not in OBJECTIVES:
            raise ValueError(f"{path}: objective must be one of {', '.join(OBJECTIVES)}, got {sol.objective!r}")
        if not sol.settings.get("game"):
            if not allow_unrecorded:
                raise ValueError(f"{path} does not record the game it solves (no fingerprint: written by an older "
                                 f"madr, or edited); re-solve it with `madr grid`, or accept it knowingly "
                                 f"(allow_unrecorded=True; CLI: --allow-unrecorded-grid)")
            import warnings

            (warn or (lambda m: warnings.warn(m, stacklevel=2)))(
                f"{path} records no game fingerprint; only its system name ({sol.system_name}) is checked")
        return sol


SECONDS_PER_CELL_STEP = 2e-7  # hj_reachability, very_high accuracy, this project's 2-core CPU (Dubins 101^3: 264 s)
# Peak memory of a solve: the process before it (JAX and XLA) plus, per cell, the stored values and about 70
# float32 working arrays of the grid's shape (hj_reachability's upwind gradients, Hamiltonian, RK stages). Fitted
# to peak resident memory at very_high accuracy: dubins6d's 3D reduction at 101^3 956 MB, 4D 41^4 1,314 MB,
# 4D 41 x 41 x 81 x 81 3,487 MB (MiB; this formula: 0.96x, 1.12x, 1.15x; the 16 arrays used before: 0.1-0.3x).
RUNTIME_BYTES = 600 * 2**20
WORKING_ARRAYS = 70


def grid_cost(system: System, shape: Sequence[int], n_times: int, horizon: float,
              domain: Box | None = None) -> dict:
    """Rough cost of ``solve_grid`` before it runs: ``bytes``, the process's peak memory (``RUNTIME_BYTES`` plus
    the stored values and ``WORKING_ARRAYS`` float32 arrays of the grid's shape; within about 20% where
    measured) and ``seconds`` (cells x time steps x a measured cost per cell and step; time steps from the CFL
    condition, 0.75 x min_i dx_i / |dx_i/dt|, with |dx/dt| the largest over 4,096 sampled states and the input
    sets' corners; good to a factor of a few)."""
    domain = domain or system.sampling_box
    shape = np.asarray(shape)
    cells = float(np.prod(shape.astype(np.float64)))
    widths = np.asarray(domain.hi, float) - np.asarray(domain.lo, float)
    for i in system.angle_dims:
        widths[i] = 2 * np.pi
    dx = widths / np.maximum(shape - 1, 1)
    xs = system.sample_states(jax.random.PRNGKey(0), 4096) if domain is system.sampling_box else \
        system.project(domain.sample(jax.random.PRNGKey(0), (4096,)))
    us = jnp.asarray(np.broadcast_to(system.control_set.sample(jax.random.PRNGKey(1), (4096,)),
                                     (4096, system.control_dim)))
    ds = jnp.asarray(np.broadcast_to(system.disturbance_set.sample(jax.random.PRNGKey(2), (4096,)),
                                     (4096, system.disturbance_dim)))
    speed = np.max(np.abs(np.asarray(system.batch_dynamics(xs, us, ds))), axis=0) * 1.5  # margin for extremes
    rate = float(np.sum(speed / dx))
    steps = max(1.0, horizon * rate / 0.75)
    return {"cells": cells, "bytes": RUNTIME_BYTES + cells * 4 * (n_times + WORKING_ARRAYS), "steps": steps,
            "seconds": cells * steps * SECONDS_PER_CELL_STEP}


class GridSolveError(ValueError):
    """A grid solve that cannot give ground truth (non-finite dynamics or values, over its time limit)."""


class _Watch:
    """hj_reachability's progress-bar slot, used as a wall-clock guard: at every solver sub-step (a host
    callback) it checks the clock, and past ``limit_s`` it raises, which stops the compiled solve; with
    ``progress`` it also shows a tqdm bar of simulated seconds."""

    reference_time = 0.0  # hj_reachability measures progress from here (our times start at 0)

    def __init__(self, total: float, limit_s: float | None, progress: bool):
        self.total, self.limit_s, self.progress = float(total), limit_s, progress
        self.t0, self.reached, self.tripped, self._bar = time.perf_counter(), 0.0, False, None

    def _check(self, n):
        self.reached = float(n)
        if self._bar is not None:
            self._bar.update(self.reached - self._bar.n)
        if self.limit_s is not None and time.perf_counter() - self.t0 > self.limit_s:
            self.tripped = True
            raise TimeoutError("grid solve over its wall-clock limit")

    def update_to(self, n):
        jax.experimental.io_callback(self._check, None, n, ordered=True)

    def __enter__(self):
        if self.progress:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, unit="sim_s", desc="grid", dynamic_ncols=True)
        return self

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()


def check_grid_dynamics(system: System, states, max_states: int = 2_000_000) -> None:
    """``GridSolveError`` naming a state where ``l``, ``f``, ``g`` or ``w`` is not finite (a solver would loop
    forever on an infinite speed, or return NaN); grids larger than ``max_states`` are checked on a strided
    subset."""
    states = jnp.asarray(states).reshape(-1, system.state_dim)
    if states.shape[0] > max_states:
        states = states[:: -(-states.shape[0] // max_states)]
    probe = jax.jit(system.batch_finite)
    for i in range(0, states.shape[0], 262_144):
        part = states[i:i + 262_144]
        ok = np.asarray(probe(part))
        if not ok.all():
            x = np.asarray(part[int(np.argmin(ok))]).round(4).tolist()
            raise GridSolveError(f"{system.name}: l, f, g or w is not finite at the grid state {x} "
                                 f"({int((~ok).sum())} of {len(ok)} states checked in this block); no grid "
                                 f"solution can be ground truth there (shift the grid or fix the dynamics)")


def solve_grid(system: System, points: int | Sequence[int] = 101, taus: Sequence[float] | None = None,
               objective: str = "avoid", accuracy: str = "very_high", domain: Box | None = None,
               progress: bool = True, max_seconds: float | None = None) -> GridSolution:
    """Solve the game of ``objective`` (``madr.objectives``) on a grid over ``domain`` (default: the sampling box).

    Refused (``GridSolveError``) before solving where the dynamics or ``l`` are not finite on the grid, and
    after it where any value is not finite; ``max_seconds`` stops a solve that runs longer (checked at every
    solver sub-step, so it holds when the time step collapses)."""
    n = system.state_dim
    if n > MAX_GRID_DIMS:
        raise ValueError(f"grid solving supports at most {MAX_GRID_DIMS} state dims; {system.name} has {n}")
    obj = check_objective_for_system(objective, system)
    if accuracy not in ACCURACIES:
        raise ValueError(f"accuracy must be one of {', '.join(ACCURACIES)}; got {accuracy!r}")
    shape = (points,) * n if isinstance(points, int) else tuple(points)
    if len(shape) != n or any(int(k) < 5 for k in shape):
        raise ValueError(f"grid points must be one integer >= 5 or {n} of them, got {points!r}")
    if taus is None:
        taus = np.linspace(0.0, system.horizon, 11)
    taus = np.asarray(taus, np.float64)
    if taus[0] != 0.0 or np.any(np.diff(taus) <= 0):
        raise ValueError("taus must start at 0 and increase")
    domain = domain or system.sampling_box
    periodic = tuple(system.angle_dims)
    lo, hi = domain.lo.copy(), domain.hi.copy()
    for i in periodic:
        lo[i], hi[i] = -np.pi, np.pi
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32)), shape, periodic_dims=periodic)
    check_grid_dynamics(system, grid.states)
    l, h = (a.reshape(grid.shape) for a in jax.vmap(lambda x: obj.margins(system, x))(grid.states.reshape(-1, n)))
    post = lambda t, v: obj.backward(l, h, v)
    settings = hj.SolverSettings.with_accuracy(accuracy, value_postprocessor=post)
    t0 = time.perf_counter()
    with _Watch(taus[-1], max_seconds, progress) as watch:
        try:
            values = hj.solve(settings, GridDynamics(system), grid, jnp.asarray(-taus, jnp.float32),
                              obj.terminal(l, h), progress_bar=watch)
            values = np.asarray(jax.block_until_ready(values))
        except Exception:
            if not watch.tripped:
                raise
            raise GridSolveError(f"{system.name}: the grid solve passed its limit of {max_seconds:g} s having "
                                 f"reached time-to-go {watch.reached:.4g} of {taus[-1]:g} s") from None
    wall = time.perf_counter() - t0
    bad = int(values.size - np.count_nonzero(np.isfinite(values)))
    if bad:
        raise GridSolveError(f"{system.name}: {bad:,} of {values.size:,} grid values are not finite (NaN or inf) "
                             f"after the solve; not saved (check the dynamics and the grid's domain)")
    axes = [np.asarray(c) for c in grid.coordinate_vectors]
    from madr.systems.provenance import fingerprint

    meta = {"accuracy": accuracy, "shape": list(shape), "solve_s": round(wall, 3), "cfl": float(settings.CFL_number),
            "domain_lo": lo.tolist(), "domain_hi": hi.tolist(), "bytes": int(values.nbytes),
            "game": fingerprint(system)}
    return GridSolution(system.name, axes, taus, values, periodic, objective, meta)


def solve_game(system: System, points: int | Sequence[int] = 101, taus: Sequence[float] | None = None,
               objective: str = "avoid", accuracy: str = "very_high", reduction_options: dict | None = None,
               spec: str | None = None, system_params: dict | None = None, progress: bool = True,
               max_seconds: float | None = None, domain: Box | None = None) -> GridSolution:
    """Ground truth for ``system``: on its own grid, or, where it declares ``reduction()``, on the reduced
    system's grid, lifted back by ``lifted_value``. The solution records the game it describes
    (``settings["game"]``, the full system's fingerprint), how to rebuild it (``system_spec``,
    ``system_params``) and the reduction (``reduction``: system, options, note, exact, and ``game``, the
    reduced game's fingerprint, which is what the values depend on). ``domain`` (default the sampling box) is
    the grid's, on the system's own state (``grid_domain``); not with a reduction."""
    from madr.systems.provenance import fingerprint

    options = dict(reduction_options or {})
    red = system.reduction(**options)
    target = red.system if red is not None else system
    if domain is not None:
        _check_no_reduction(system, red)
    if taus is None:
        taus = np.linspace(0.0, system.horizon, 11)
    sol = solve_grid(target, points, taus, objective=objective, accuracy=accuracy, progress=progress,
                     max_seconds=max_seconds, domain=domain)
    reduced_game = sol.settings["game"]  # what solve_grid recorded: the game it solved
    sol.settings["game"] = fingerprint(system)
    sol.settings["system_spec"] = spec
    sol.settings["system_params"] = dict(system_params or {})
    if red is not None:
        sol.settings["lifted_from"] = spec or system.name
        sol.settings["reduction"] = {"system": target.name, "options": options, "note": red.note,
                                     "exact": red.exact, "game": reduced_game}
    return sol


@dataclass(frozen=True)
class GridReport:
    """What ``solve_to_file`` saved at ``out`` (as given): the ``solution``, and the process's peak memory in
    MB after the solve (``peak_mb``)."""

    out: str | Path
    solution: GridSolution = field(repr=False)
    peak_mb: float

    def record(self) -> dict:
        sol = self.solution
        return {"system": sol.system_name, "shape": sol.settings["shape"], "cells": int(np.prod(sol.values.shape[1:])),
                "times": len(sol.taus), "horizon": float(sol.taus[-1]), "objective": sol.objective,
                "accuracy": sol.settings["accuracy"], "solve_s": sol.settings["solve_s"],
                "values_mb": sol.values.nbytes / 2**20, "peak_mb": self.peak_mb, "out": str(self.out)}

    def to_json(self) -> str:
        from madr.files import json_text

        return json_text(self.record())

    def to_markdown(self) -> str:
        """One line: the grid, the times, the game, the solve's time and memory, and where it went."""
        m = self.record()
        return (f"grid {m['system']}: {m['shape']} ({m['cells']:,} cells), {m['times']} times to tau={m['horizon']:g} "
                f"s, {m['objective']}, accuracy={m['accuracy']}: solved in {m['solve_s']:.1f} s, values "
                f"{m['values_mb']:.1f} MB, peak process memory {m['peak_mb']:,.0f} MB -> {m['out']}")


def solve_to_file(spec: str, out: str | Path, *, points: int | Sequence[int] = 101, params: dict | None = None,
                  objective: str = "avoid", times: int = 11, horizon: float | None = None,
                  accuracy: str = "very_high", max_hours: float = 2.0, progress: bool = True,
                  bounds: dict | None = None, log=None) -> GridReport:
    """``solve_game`` for the system ``spec`` with ``params`` (``split_grid_params``: the system's and its
    reduction's), ``points`` per dimension (one count for all, or one per dimension) and ``times`` times-to-go
    evenly spaced to ``horizon`` (default the system's), on the domain ``grid_domain(system, bounds)``, saved
    to ``out``. Refused before solving where ``grid_cost`` exceeds the free memory or ``max_hours``; the solve
    itself stops at ``max_hours``. ``log``: told the reduction solved and the estimate."""
    import resource

    from madr.training.run import available_memory

    system, system_params, options = split_grid_params(spec, dict(params or {}))
    counts = [points] if isinstance(points, int) else list(points)
    if not counts or any(k < 5 for k in counts):
        raise ValueError(f"points must be >= 5 points per dimension, got {_points_text(points)}")
    if times < 2:
        raise ValueError(f"times must be an integer >= 2, got {times}")
    if not (math.isfinite(max_hours) and max_hours > 0):
        raise ValueError(f"max_hours must be > 0 hours (a finite number), got {max_hours}")
    horizon = system.horizon if horizon is None else horizon
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be > 0 seconds (a finite number), got {horizon}")
    red = system.reduction(**options)
    target = red.system if red is not None else system
    try:
        check_objective_for_system(objective, target)
    except ValueError as exc:
        raise ValueError(f"objective: {exc}") from None
    if target.state_dim > MAX_GRID_DIMS:
        raise ValueError(f"grid solving supports at most {MAX_GRID_DIMS} state dims; {target.name} has "
                         f"{target.state_dim} (a system can declare an exact reduction())")
    if len(counts) not in (1, target.state_dim):
        raise ValueError(f"points must be one count or {target.state_dim} (one per dimension of {target.name}: "
                         f"{', '.join(target.state_names)}), got {_points_text(points)}")
    shape = tuple(counts) * (target.state_dim // len(counts))
    domain = grid_domain(system, bounds) if bounds else None
    if domain is not None:
        _check_no_reduction(system, red)
    cost = grid_cost(target, shape, times, horizon, domain)
    free = available_memory()
    points = _points_text(points)
    if free and cost["bytes"] > free:
        raise ValueError(f"points {points}: {cost['cells']:,.0f} cells need about {cost['bytes'] / 2**30:,.1f} GiB, "
                         f"{free / 2**30:.1f} GiB are free; use fewer points per dimension")
    if cost["seconds"] > max_hours * 3600:
        raise ValueError(f"points {points}: estimated {cost['seconds'] / 3600:,.1f} h ({cost['cells']:,.0f} cells x "
                         f"{cost['steps']:,.0f} time steps), over `max_hours` {max_hours:g}; use fewer points or "
                         f"raise `max_hours`")
    log = log or (lambda m: None)
    if red is not None:
        log(f"{spec}: solving the exact reduction {red.system.name} ({red.note})")
    log(f"estimated: about {cost['bytes'] / 2**20:,.4g} MB peak memory (within about 20% where measured) and "
        f"{cost['seconds']:,.3g} s (a factor of a few either way)")
    try:
        sol = solve_game(system, shape, np.linspace(0.0, horizon, times), objective=objective, accuracy=accuracy,
                         reduction_options=options, spec=spec, system_params=system_params, progress=progress,
                         max_seconds=max_hours * 3600, domain=domain)
    except GridSolveError as exc:  # over the time limit: named by the parameter that set it
        msg = str(exc).replace(f"limit of {max_hours * 3600:g} s", f"`max_hours` {max_hours:g}")
        raise GridSolveError(msg) from None
    sol.save(out)
    return GridReport(out, sol, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def _check_no_reduction(system: System, red) -> None:
    if red is not None:
        raise ValueError(f"bounds: {system.name} is solved through its reduction {red.system.name}, whose state "
                         f"is not the system's; a wider domain is not supported there")


def _points_text(points) -> str:
    return str(points) if isinstance(points, int) else ",".join(map(str, points))


def grid_domain(system: System, bounds: dict) -> Box:
    """The sampling box with the ranges ``bounds`` names (state name -> ``(lo, hi)``) in place of its own: a grid's
    domain wider than the states a learned value is trained and compared on. Refused (``ValueError`` starting
    with ``bounds``) for a name that is not one of the system's states, an angle (periodic on [-pi, pi)), a
    range that is not finite with lo < hi, or one that does not contain the box's own (outside its domain a
    grid clamps the state, so a comparison on the box would read clamped values)."""
    box = system.sampling_box
    lo, hi = np.array(box.lo, float), np.array(box.hi, float)
    names = list(system.state_names)
    for name, pair in bounds.items():
        if name not in names:
            raise ValueError(f"bounds: {name!r} is not a state of {system.name} (its states: {', '.join(names)})")
        i = names.index(name)
        a, b = (float(v) for v in pair)
        if i in system.angle_dims:
            raise ValueError(f"bounds: {name} is an angle, periodic on [-pi, pi); its range is fixed")
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise ValueError(f"bounds: {name} needs finite lo < hi, got {a:g}:{b:g}")
        if a > lo[i] or b < hi[i]:
            raise ValueError(f"bounds: {name}={a:g}:{b:g} must contain the sampling box's {lo[i]:g}:{hi[i]:g} "
                             f"(the states a learned value is compared on)")
        lo[i], hi[i] = a, b
    return Box(lo, hi)


def split_grid_params(spec: str, params: dict):
    """``(system, system_params, reduction_options)`` from ``madr grid --param`` values: keys the system's
    factory takes build the system, the rest must be options of its ``reduction`` (``ValueError`` otherwise)."""
    from madr.systems import make_system, system_parameters

    allowed = system_parameters(spec)
    system_params = {k: v for k, v in params.items() if allowed is None or k in allowed}
    system = make_system(spec, **system_params)
    options = {k: v for k, v in params.items() if k not in system_params}
    for key in options:
        if key not in system.reduction_options():
            raise ValueError(f"params {key}: not a parameter of {spec} (allowed: "
                             f"{', '.join(list(allowed or []) + list(system.reduction_options()))})")
    try:
        system.reduction(**options)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"params: {exc}") from None
    return system, system_params, options


def is_lifted(solution: GridSolution) -> bool:
    """Whether the solution is of a reduction (values of full states come through ``lifted_value``)."""
    return bool(solution.settings.get("lifted_from"))


def solution_system(solution: GridSolution) -> System:
    """The full system a lifted solution describes, rebuilt from its recorded spec and parameters: a system
    name only (an import path recorded in the file is refused, never imported; pass ``system=`` instead)."""
    from madr.systems.registry import make_recorded_system

    spec = solution.settings.get("system_spec") or solution.settings["lifted_from"]
    return make_recorded_system(spec, solution.settings.get("system_params", {}), "the grid")


def lifted_value(solution: GridSolution, states, tau_index: int = -1, system: System | None = None):
    """Value of full states through the solution's reduction (identity if the solution is for the system itself).

    ``system``: the full system (its ``reduction`` maps states); rebuilt from the solution's record if omitted.
    """
    states = jnp.asarray(states, jnp.float32)
    if is_lifted(solution):
        system = solution_system(solution) if system is None else system
        options = solution.settings.get("reduction", {}).get("options", {})
        red = system.reduction(**options)
        if red is None:
            raise ValueError(f"grid is a reduction of {solution.settings['lifted_from']}, but {system.name} "
                             f"declares no reduction")
        states = jax.vmap(red.lift)(states)
    return solution.interpolate(states, tau_index)
