"""Where systems come from: a name, an import path, or an installed package.

A config's ``system`` (and every command's SYSTEM argument) is a *system
spec*, resolved in this order:

1. a name registered in this process (``register_system``) or built in
   (``BUILTIN``: ``dubins6d``, ``quadrotor13d``, ...);
2. a name an installed package declares in the entry-point group
   ``madr.systems`` (``[project.entry-points."madr.systems"] mygame =
   "mypkg.games:MyGame"``);
3. an import path ``package.module:factory`` (any callable returning a
   ``System``; a class is a callable).

``make_system(spec, **params)`` calls the factory with the config's
``system_params``. A factory's parameters are its signature's named
arguments, or the tuple in its ``system_parameters`` attribute if it has one
(for factories that pass ``**kwargs`` on). Every failure is a
``SystemSpecError`` whose message is one line naming the spec.

Files are data. A spec *recorded in a file* (a checkpoint header, a
``config.yaml``, a grid) is built by ``make_recorded_system``, which takes
names only (built in, registered in this process, or declared by an
installed package): an import path read from a file is never imported
unless the caller names it too (``trusted``), so opening a run cannot run
code that the run's author chose.
"""
from __future__ import annotations

import importlib
import inspect
import re
from importlib import metadata
from typing import Callable

from madr.systems.base import System

ENTRY_POINT_GROUP = "madr.systems"
_IMPORT_PATH = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")

BUILTIN: dict[str, Callable[..., System]] = {}
_REGISTERED: dict[str, Callable[..., System]] = {}


class SystemSpecError(ValueError):
    """A system spec that cannot be resolved or built; the message is one line."""


def register_system(name: str, factory: Callable[..., System]) -> None:
    """Make ``name`` resolve to ``factory`` in this process (a later call replaces an earlier one).

    For runs that other processes (the CLI) must reopen, prefer an import path
    or an entry point: a registration lives only as long as the process.
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise SystemSpecError(f"system name must be a non-empty string without ':', got {name!r}")
    if not callable(factory):
        raise SystemSpecError(f"system factory for {name!r} must be callable, got {factory!r}")
    _REGISTERED[name] = factory


def entry_point_systems() -> dict[str, metadata.EntryPoint]:
    """Systems declared by installed packages in the ``madr.systems`` entry-point group."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def known_names() -> list[str]:
    return sorted(set(BUILTIN) | set(_REGISTERED) | set(entry_point_systems()))


def is_import_path(spec: str) -> bool:
    return bool(_IMPORT_PATH.match(spec))


def spec_problem(spec, field: str | None = None) -> str | None:
    """Why ``spec`` cannot name a system (syntax and known names only; import paths are resolved later).

    With ``field`` the message names that config field, else the spec."""
    if isinstance(spec, str) and (is_import_path(spec) or spec in BUILTIN or spec in _REGISTERED
                                  or spec in entry_point_systems()):
        return None
    names = ", ".join(known_names())
    if field:
        return f"{field} must be one of {names} or an import path 'package.module:factory', got {spec!r}"
    return f"unknown system {spec!r} (allowed: {names}, or an import path 'package.module:factory')"


def _import(path: str, what: str):
    module_name, attr = path.split(":", 1)
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise SystemSpecError(f"{what} {path!r}: cannot import module {module_name!r} ({exc}); is it installed or "
                              f"on PYTHONPATH (run from its directory)?") from None
    except Exception as exc:  # a user's module that fails while importing
        first = (str(exc).splitlines() or [""])[0]
        raise SystemSpecError(f"{what} {path!r}: importing {module_name!r} failed: {type(exc).__name__}: "
                              f"{first}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise SystemSpecError(f"{what} {path!r}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def resolve_factory(spec: str) -> Callable[..., System]:
    """The factory a spec names (see the module docstring for the order)."""
    problem = spec_problem(spec)
    if problem:
        raise SystemSpecError(problem)
    if spec in _REGISTERED:
        return _REGISTERED[spec]
    if spec in BUILTIN:
        return BUILTIN[spec]
    eps = entry_point_systems()
    if spec in eps:
        try:
            factory = eps[spec].load()
        except Exception as exc:
            raise SystemSpecError(f"system {spec!r} (entry point {eps[spec].value!r}) failed to load: "
                                  f"{type(exc).__name__}: {exc}") from None
    else:
        factory = _import(spec, "system")
    if not callable(factory):
        raise SystemSpecError(f"system {spec!r} is not callable (a System class or a function returning one)")
    return factory


def factory_parameters(factory: Callable) -> list[str] | None:
    """Named parameters of a factory; ``None`` if it takes arbitrary keywords (nothing to check)."""
    declared = getattr(factory, "system_parameters", None)
    if declared is not None:
        return list(declared)
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return None
    names = []
    for p in sig.parameters.values():
        if p.kind is p.VAR_KEYWORD:
            return None
        if p.name in ("self", "name") or p.kind is p.VAR_POSITIONAL:
            continue
        names.append(p.name)
    return names


def system_parameters(spec: str) -> list[str] | None:
    """Names ``system_params`` may hold for ``spec`` (``None``: not checkable before the call)."""
    return factory_parameters(resolve_factory(spec))


def check_system_params(spec: str, params: dict, field: str | None = None) -> None:
    """Every key of ``params`` is a parameter of ``spec``'s factory; the message names ``field`` (a config
    field such as ``system_params``) where given."""
    if not isinstance(params, dict):
        raise SystemSpecError(f"{field or 'system_params'} must be a mapping of constructor arguments")
    allowed = system_parameters(spec)
    if allowed is None:
        return
    for key in params:
        if key not in allowed:
            what = f"field '{field}.{key}' for {spec}" if field else f"parameter {key!r} for system {spec}"
            raise SystemSpecError(f"unknown {what} (allowed: {', '.join(allowed) or 'none'})")


def is_name(spec) -> bool:
    """Whether ``spec`` is a system *name* (built in, registered here, or an installed entry point)."""
    return isinstance(spec, str) and (spec in BUILTIN or spec in _REGISTERED or spec in entry_point_systems())


def make_recorded_system(spec, params, where: str, trusted=()) -> System:
    """The system a file records (``spec`` and ``params`` read from ``where``), built without importing
    anything the file names: ``spec`` must be a system name, or an import path listed in ``trusted`` (the specs
    this caller's user named: ``--system``, ``system=``). Refusals are one-line ``SystemSpecError``."""
    if not isinstance(spec, str):
        raise SystemSpecError(f"{where} records no usable system (got {spec!r})")
    if not is_name(spec) and spec not in tuple(trusted):
        if is_import_path(spec):
            raise SystemSpecError(
                f"{where} records the system {spec!r}, an import path; madr does not import code named in a file. "
                f"If you trust that code, name it yourself: --system {spec} (CLI) or system= (Python)")
        raise SystemSpecError(f"{where} records an unknown system {spec!r} (allowed: {', '.join(known_names())})")
    if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
        raise SystemSpecError(f"{where} records system_params that are not a mapping of names: {params!r}")
    return make_system(spec, **params)


def make_system(spec: str, **params) -> System:
    """Build the system a spec names with ``params``; every failure is a one-line ``SystemSpecError``."""
    factory = resolve_factory(spec)
    check_system_params(spec, params)
    try:
        system = factory(**params)
    except (TypeError, ValueError) as exc:
        first = (str(exc).splitlines() or [""])[0]
        raise SystemSpecError(f"system {spec} with system_params {params}: {first}") from None
    if not isinstance(system, System):
        raise SystemSpecError(f"system {spec!r} returned {type(system).__name__}, not a madr System")
    return system
