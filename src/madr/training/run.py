"""The one run loop: run directory, checkpoints, resume, NaN guard, metrics, progress, summary.

``train(cfg, out, system=None)`` builds the method ``cfg.method`` names
(``madr.training.method.METHODS``) and drives it. The run directory holds
``config.yaml``, ``metrics.jsonl`` (one JSON object a line: records every
``log_every`` iterations, events such as datasets and leaderboards),
``checkpoint_<step>.npz`` (atomic; the newest ``keep`` kept) and, at the
end, ``summary.json``. A resumed run continues from the newest checkpoint and
reproduces an uninterrupted one bit for bit on the same machine.

``load_value(path, system=None)`` is the hand-off to evaluation: the
method's loaded form (``TrainedValue`` or ``ISAACSAgent``).
"""
from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from madr import __version__
from madr.systems import System, fingerprint, game_difference, make_system
from madr.systems.registry import SystemSpecError
from madr.training.checkpoint import latest_checkpoint, read_checkpoint, save_checkpoint
from madr.training.config import ConfigError, RunConfig, config_from_dict, save_config
from madr.training.method import RunDirError, TrainingDiverged, method_class


@dataclass
class TrainResult:
    run_dir: Path
    steps: int
    final_loss: float
    wall_s: float
    checkpoint: Path
    finished: bool = False  # True: --resume found the run already finished and changed nothing


# ----- systems of runs ---------------------------------------------------------------
def build_system(cfg: RunConfig) -> System:
    """``cfg.system`` with ``cfg.system_params``; a spec that cannot be built is a one-line ``ConfigError``."""
    try:
        return make_system(cfg.system, **cfg.system_params)
    except SystemSpecError as exc:
        hint = ""
        if cfg.system.startswith("__main__:"):
            hint = " (a system defined in a script or notebook: move it into a module, or pass system= in Python)"
        raise ConfigError(f"config error: {exc}{hint}") from None


def system_for_run(cfg: RunConfig, system: System | None) -> tuple[RunConfig, System]:
    """The system a run trains and the config that records it.

    Without ``system``, ``cfg.system`` is built. With a ``System`` object, the
    object is used; the config keeps ``cfg.system`` if that builds the same game,
    else records the object's class as an import path (rebuilt with
    ``system_params`` by other processes; where that does not give the same
    game, those need ``system=`` too, and a warning says so).
    """
    if system is None:
        return cfg, build_system(cfg)
    if not isinstance(system, System):
        raise ConfigError(f"config error: system must be a madr System, got {type(system).__name__}")
    fp = fingerprint(system)
    try:
        if game_difference(fingerprint(make_system(cfg.system, **cfg.system_params)), fp) is None:
            return cfg, system
    except SystemSpecError:
        pass
    cls = type(system)
    path = f"{cls.__module__}:{cls.__qualname__}"
    cfg = config_from_dict({**cfg.to_dict(), "system": path})
    try:
        same = game_difference(fingerprint(make_system(path, **cfg.system_params)), fp) is None
    except SystemSpecError:
        same = False
    if not same:
        warnings.warn(f"the system object is recorded as {path!r} with system_params {cfg.system_params}, which "
                      f"does not rebuild the same game: reopen this run with system= (Python) only", stacklevel=3)
    return cfg, system


def check_same_game(saved_meta: dict, system: System, where) -> None:
    diff = game_difference(saved_meta.get("system_fingerprint"), fingerprint(system), ("run", "system given"))
    if diff:
        raise RunDirError(f"{where} was trained on a different game than the system built now: {diff}")


# ----- run directory -------------------------------------------------------------------
def check_run_dir(cfg: RunConfig, out: Path, resume: bool):
    """``(saved, latest)``: the newest checkpoint's contents to resume from (None for a fresh run) and its path.

    Raises ``RunDirError`` when the directory does not fit the request: nothing to
    resume, a different config on resume, or an existing run without ``resume``.
    """
    latest = latest_checkpoint(out)
    if resume:
        if latest is None:
            raise RunDirError(f"nothing to resume: {out} has no checkpoint_*.npz")
        saved = read_checkpoint(latest)
        saved_cfg = config_from_dict(saved["config"])
        if saved_cfg != cfg:
            diff = config_diff(saved_cfg.to_dict(), cfg.to_dict())
            raise RunDirError(f"--resume continues the run's own config; these differ: {diff}")
        return saved, latest
    if latest is not None:
        raise RunDirError(f"{out} already holds a run ({latest.name}); pass --resume to continue it or choose a new --out")
    return None, None


def trim_metrics(path: Path, last_step: int) -> None:
    """Drop metric lines past ``last_step`` (left by a run killed after its last checkpoint)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by a kill
        step = rec.get("step", 0)
        if step < last_step or (step == last_step and "event" not in rec):
            keep.append(line)  # events at last_step are redone by the resumed run
    path.write_text("".join(l + "\n" for l in keep))


def open_run_dir(cfg: RunConfig, out: Path, resume: bool, start: int) -> Path:
    """Create ``out``, write ``config.yaml``, and trim (resume from ``start``) or clear ``metrics.jsonl``."""
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    metrics_path = out / "metrics.jsonl"
    if resume:
        trim_metrics(metrics_path, start)
    elif metrics_path.exists():
        metrics_path.unlink()
    return metrics_path


def config_diff(a: dict, b: dict, prefix: str = "") -> str:
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            sub = config_diff(va, vb, f"{prefix}{key}.")
            if sub:
                out.append(sub)
        elif va != vb:
            out.append(f"{prefix}{key}: run has {va!r}, asked {vb!r}")
    return "; ".join(out)


def _all_finite(tree) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree_util.tree_leaves(tree))


def progress_bar(enabled: bool, total: int, initial: int, unit: str = "step", desc: str = "train"):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit=unit, dynamic_ncols=True, desc=desc,
                smoothing=0.05)


# ----- the loop ----------------------------------------------------------------------------
def train(cfg: RunConfig, out_dir: str | Path, resume: bool = False, progress: bool = True,
          system: System | None = None) -> TrainResult:
    """Train (or resume) ``cfg`` in ``out_dir`` with the method ``cfg.method``; returns the final checkpoint.

    ``system``: a ``System`` object to train instead of building ``cfg.system``
    (see ``system_for_run`` for what the run directory records).
    """
    out = Path(out_dir)
    cfg, system = system_for_run(cfg, system)
    saved, latest = check_run_dir(cfg, out, resume)
    if saved is not None:
        check_same_game(saved["meta"], system, out)
        if saved["step"] >= method_class(cfg.method).total_of(cfg):  # finished: nothing to do, nothing rewritten
            return TrainResult(out, saved["step"], float(saved["meta"].get("loss", float("nan"))),
                               float(saved["meta"].get("wall_s", 0.0)), latest, finished=True)
    method = method_class(cfg.method)(cfg, system)
    start, prior_wall = 0, 0.0
    if saved is not None:
        method.restore(saved)
        start = saved["step"]
        prior_wall = float(saved["meta"].get("wall_s", 0.0))
    metrics_path = open_run_dir(cfg, out, resume, start)
    meta = {"system": system.name, "objective": cfg.objective, "method": cfg.method, "madr_version": __version__,
            "backend": jax.default_backend(), "system_fingerprint": fingerprint(system)}
    bar = progress_bar(progress, method.total, start, method.unit, method.desc)
    t0 = time.perf_counter()
    window: dict[str, list[float]] = {}
    last_ckpt = latest
    loss = float("nan")
    m: dict = {}
    try:
        with open(metrics_path, "a") as metrics:
            for k in range(start, method.total):
                for event in method.before(k, bar):
                    metrics.write(json.dumps(event) + "\n")
                m = method.step(k)
                done = k + 1
                problem = method.divergence(m, done)
                if problem:
                    metrics.write(json.dumps({"step": done, "event": "diverged", "loss": str(m.get("loss"))}) + "\n")
                    where = last_ckpt.name if last_ckpt else "none written yet"
                    raise TrainingDiverged(f"{problem}; stopped without saving. Last good checkpoint: {where}. "
                                           f"{method.hint()}".rstrip())
                if not m.get("warmup"):
                    loss = m.get("loss", loss)
                for key, v in m.items():
                    window.setdefault(key, []).append(v)
                for event in method.after(done):
                    metrics.write(json.dumps(event) + "\n")
                bar.update(1)
                bar.set_postfix(method.postfix(m), refresh=False)
                wall = prior_wall + time.perf_counter() - t0
                if done % method.log_every == 0 or done == method.total:
                    rec = {"step": done, **method.record(done, window, m), "wall_s": round(wall, 3)}
                    metrics.write(json.dumps(rec) + "\n")
                    metrics.flush()
                    window = {}
                if done % method.checkpoint_every == 0 or done == method.total:
                    if not _all_finite(method.params):
                        raise TrainingDiverged(f"parameters became non-finite at {method.unit} {done}; not saved. "
                                               f"Last good checkpoint: {last_ckpt.name if last_ckpt else 'none'}")
                    last_ckpt = save_checkpoint(
                        out, done, method.params, method.opt_state, cfg.to_dict(),
                        {**meta, "wall_s": wall, "loss": loss, **method.checkpoint_meta(done)},
                        keep=method.keep, extra=method.extra_arrays())
    finally:
        bar.close()
    wall = prior_wall + time.perf_counter() - t0
    summary = {"steps": method.total, "final_loss": loss, "wall_s": round(wall, 2), **method.summary(),
               "checkpoint": last_ckpt.name if last_ckpt else None,
               **{k: v for k, v in meta.items() if k != "system_fingerprint"}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return TrainResult(out, method.total, loss, wall, last_ckpt)


# ----- the hand-off ------------------------------------------------------------------------
def load_value(path: str | Path, system: System | None = None):
    """Load a run directory (its newest checkpoint) or one checkpoint file.

    Returns the method's loaded form: a ``TrainedValue`` for the value methods,
    an ``ISAACSAgent`` for ISAACS (both with ``config``, ``system``, ``step``,
    ``meta`` and ``value(xs, taus)``). ``system``: the ``System`` object to use
    instead of building the config's (it must describe the same game).
    """
    path = Path(path)
    ckpt = latest_checkpoint(path) if path.is_dir() else path
    if ckpt is None or not ckpt.exists():
        raise RunDirError(f"no checkpoint found at {path}")
    saved = read_checkpoint(ckpt)
    cfg = config_from_dict(saved["config"])
    system = build_system(cfg) if system is None else system
    check_same_game(saved["meta"], system, path)
    return method_class(cfg.method).load(saved, cfg, system)
