"""The interface the run loop drives, and the errors a run can end with.

A *method* (DeepReach with optional MPC supervision in ``trainer.py``,
ISAACS in ``madr.baselines.isaacs``) is built from ``(cfg, system)`` and
owns everything numeric about training; ``madr.training.run`` owns the run
directory, the loop, checkpoints, the NaN guard, metrics, progress and the
summary. One loop iteration ``k`` (0-based; ``done = k + 1``) calls, in
order: ``before(k)`` (events to log, e.g. a fresh MPC dataset), ``step(k)``
(the numbers of that iteration), ``after(done)`` (events, e.g. a leaderboard
re-rank). ``METHODS`` is the one place a method is named: its class
(``module:Class``, imported only when a run needs it), the MPC perspectives
that label its value, the config sections of its own and the field that
sets a run's length, so the loop and the config import none of them.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint is kept."""


class OutOfMemory(RuntimeError):
    """The run needs more memory than the machine has (estimated before the start, or hit during the run)."""


class RunDirError(RuntimeError):
    """The run directory does not fit the request (existing run without --resume, nothing to resume...)."""


@dataclass(frozen=True)
class MethodSpec:
    """A training method as the config and the run loop know it, without importing it.

    ``entry``: ``module:Class``, a ``Method`` subclass. ``perspectives``: the MPC perspectives whose labels
    supervise the value (``control``: player I searches against player II's gradient policy,
    ``disturbance``: the reverse); empty for a method that reads no MPC labels. ``sections``: config
    sections the method owns, ``(name, "module:Dataclass")`` (a section dataclass may define
    ``problem(prefix) -> str | None`` for checks across its fields). ``length``: the dotted config field
    that is a run's length (``--steps`` sets it).
    """

    entry: str
    perspectives: tuple[str, ...] = ()
    sections: tuple[tuple[str, str], ...] = ()
    length: str = "train.steps"


METHODS = {
    "vanilla": MethodSpec("madr.training.trainer:DeepReach"),
    "mpc": MethodSpec("madr.training.trainer:DeepReach", ("control",)),
    "madr": MethodSpec("madr.training.trainer:DeepReach", ("control", "disturbance")),
    "isaacs": MethodSpec("madr.baselines.isaacs:ISAACS",
                         sections=(("isaacs", "madr.baselines.isaacs_config:ISAACSConfig"),), length="isaacs.rounds"),
}


def _resolve(path: str):
    module, attr = path.split(":")
    return getattr(importlib.import_module(module), attr)


def method_class(name: str):
    """The class implementing method ``name`` (see ``METHODS``)."""
    return _resolve(METHODS[name].entry)


def mpc_perspectives(name: str) -> tuple[str, ...]:
    """The MPC perspectives whose labels supervise method ``name``'s value (empty: none)."""
    return METHODS[name].perspectives


def method_sections() -> dict[str, type]:
    """Every config section a registered method owns, name -> dataclass, in registration order."""
    return {section: _resolve(path) for spec in METHODS.values() for section, path in spec.sections}


class Method:
    """Base class: what a training method provides to ``madr.training.run``.

    Attributes set by subclasses: ``unit`` ("step" or "round"), ``total``
    (iterations of the run), ``log_every``, ``checkpoint_every``, ``keep``
    (checkpoints kept), ``desc`` (progress-bar label), ``params`` and
    ``opt_state`` (saved in every checkpoint).
    """

    unit = "step"
    desc = "train"

    def __init__(self, cfg, system):
        self.cfg = cfg
        self.system = system

    @staticmethod
    def total_of(cfg) -> int:
        """Iterations a run of ``cfg`` takes."""
        raise NotImplementedError

    @staticmethod
    def settings(cfg) -> str:
        """The settings a run states as it starts (one line of ``name=value``)."""
        m, t = cfg.model, cfg.train
        return (f"method={cfg.method} objective={cfg.objective} net={m.depth}x{m.width} batch={t.batch_size} "
                f"steps={t.steps} lr={t.lr:g} seed={t.seed}")

    @staticmethod
    def memory_estimate(cfg, system) -> int | None:
        """Bytes a run of ``cfg`` needs at its peak (None: no estimate); checked before anything is written."""
        return None

    def restore(self, saved: dict) -> None:
        """Take the state of ``read_checkpoint`` contents (params, opt, extra, meta)."""
        raise NotImplementedError

    def before(self, k: int, bar) -> list[dict]:
        return []

    def step(self, k: int) -> dict[str, float]:
        """One iteration; returns plain floats, ``loss`` among them (NaN where there is no loss yet)."""
        raise NotImplementedError

    def after(self, done: int) -> list[dict]:
        return []

    def divergence(self, m: dict, done: int) -> str | None:
        """A message if this iteration's numbers show divergence (default: a non-finite ``loss``)."""
        loss = m.get("loss", 0.0)
        if math.isfinite(loss) or m.get("warmup"):
            return None
        return f"loss became {loss} at {self.unit} {done}"

    def hint(self) -> str:
        return ""

    def record(self, done: int, window: dict[str, list[float]], m: dict) -> dict:
        """The metrics line written every ``log_every`` iterations (without step and wall_s)."""
        raise NotImplementedError

    def postfix(self, m: dict) -> dict:
        return {"loss": f"{m.get('loss', float('nan')):.3e}"}

    def checkpoint_meta(self, done: int) -> dict:
        return {}

    def extra_arrays(self) -> dict:
        """Named arrays of training state saved with the parameters (datasets, buffers, boards)."""
        return {}

    def summary(self) -> dict:
        return {}
