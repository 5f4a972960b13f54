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

import fcntl
import json
import os
import shutil
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import yaml

from madr import __version__
from madr import parallel as par
from madr.systems import System, fingerprint, game_difference, make_system
from madr.systems.registry import SystemSpecError, make_recorded_system
from madr.training.checkpoint import (
    CorruptCheckpoint, checkpoint_path, latest_checkpoint, list_checkpoints, newest_good_checkpoint, read_checkpoint,
    remove_stale_temporaries, save_checkpoint,
)
from madr.files import atomic_write_text, json_text
from madr.training.config import ConfigError, RunConfig, check_model_for_system, config_from_dict, save_config
from madr.training.method import OutOfMemory, RunDirError, TrainingDiverged, method_class
from madr.training.writers import TENSORBOARD_DIR, open_writers, require_tensorboard


@dataclass(frozen=True)
class TrainResult:
    """What ``train`` left in ``run_dir``: ``steps`` done (in the method's ``unit``s), the final loss, the
    wall time in seconds, the newest checkpoint; ``finished``: resuming found the run finished and changed
    nothing."""

    run_dir: Path
    steps: int
    final_loss: float
    wall_s: float
    checkpoint: Path
    finished: bool = False
    unit: str = "step"

    def to_json(self) -> str:
        return json_text({"run_dir": str(self.run_dir), "steps": self.steps, "unit": self.unit,
                          "final_loss": self.final_loss, "wall_s": self.wall_s,
                          "checkpoint": None if self.checkpoint is None else str(self.checkpoint),
                          "finished": self.finished})

    def to_markdown(self) -> str:
        """One line: what was trained, or that the run had finished."""
        if self.finished:
            return (f"{self.run_dir} is already finished ({self.steps} {self.unit}s, checkpoint "
                    f"{self.checkpoint.name}); nothing to resume, nothing changed")
        return (f"done: {self.steps} steps, final loss {self.final_loss:.4e}, wall {self.wall_s:.1f} s, "
                f"checkpoint {self.checkpoint}")


def settings_line(cfg: RunConfig) -> str:
    """The settings a run states as it starts: those its method names (``Method.settings``)."""
    return method_class(cfg.method).settings(cfg)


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
def is_run_dir(out: Path) -> bool:
    """A madr run directory: it holds a checkpoint, madr's lock file or a config.yaml that madr wrote."""
    if list_checkpoints(out) or (out / RunLock.NAME).exists():
        return True
    cfg = out / "config.yaml"
    try:
        data = yaml.safe_load(cfg.read_text()) if cfg.is_file() else None
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(data, dict) and {"system", "method", "train"} <= set(data)


def check_run_dir(cfg: RunConfig, out: Path, resume: bool, warn=None):
    """``(saved, latest)``: the newest intact checkpoint's contents to resume from (None for a fresh run) and
    its path. Reads only; nothing is written.

    Raises ``RunDirError`` when the directory does not fit the request: ``out`` a file, not writable, a
    non-empty directory that is not a madr run, nothing (intact) to resume, a different config on resume,
    or an existing run without ``resume``. Corrupt newer checkpoints are skipped with a warning.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"out {out} is a file, not a directory")
    parent = out if out.exists() else next((p for p in out.parents if p.exists()), Path("."))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunDirError(f"out {out}: {parent} is not writable")
    if out.is_dir() and any(out.iterdir()) and not is_run_dir(out):
        raise RunDirError(f"out {out} is a non-empty directory that is not a madr run; refusing to write into "
                          f"it (choose a new or empty `out`)")
    if resume:
        latest, saved = newest_good_checkpoint(out, warn)
        if latest is None:
            what = "no intact checkpoint_*.npz" if list_checkpoints(out) else "no checkpoint_*.npz"
            raise RunDirError(f"nothing to resume: {out} has {what}")
        saved_cfg = config_from_dict(saved["config"])
        if saved_cfg != cfg:
            diff = config_diff(saved_cfg.to_dict(), cfg.to_dict())
            raise RunDirError(f"resume continues the run's own config; these differ: {diff}")
        return saved, latest
    latest = latest_checkpoint(out)
    if latest is not None:
        raise RunDirError(f"{out} already holds a run ({latest.name}); pass `resume` to continue it or choose a new `out`")
    return None, None


class RunLock:
    """One writer per run directory: an exclusive ``flock`` on ``out/.madr.lock``, held while training.

    The kernel drops the lock when its process dies (``kill -9`` included), so a dead process never
    holds a run; a second live writer gets ``RunDirError`` naming the holder's pid.
    """

    NAME = ".madr.lock"

    def __init__(self, out: Path):
        self.path = Path(out) / self.NAME
        self.fd = None

    def acquire(self) -> "RunLock":
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(f"{self.path.parent} is in use by another madr process (pid {holder}); wait for it "
                              f"to finish or choose another `out`") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is not None:
            self.path.unlink(missing_ok=True)
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


def trim_metrics(path: Path, last_step: int) -> None:
    """Drop metric lines past ``last_step`` (left by a run killed after its last checkpoint), atomically: a
    kill while trimming leaves the old file whole. Lines that are not JSON objects (cut short by a kill, or
    edited) are dropped."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by a kill
        if not isinstance(rec, dict):
            continue
        step = rec.get("step", 0)
        if not isinstance(step, (int, float)) or isinstance(step, bool):
            continue
        if step < last_step or (step == last_step and "event" not in rec):
            keep.append(line)  # events at last_step are redone by the resumed run
    atomic_write_text(path, "".join(l + "\n" for l in keep))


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
def available_memory() -> int | None:
    """Bytes this machine can still give (``MemAvailable``), None where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _is_out_of_memory(exc: BaseException) -> bool:
    return isinstance(exc, MemoryError) or "RESOURCE_EXHAUSTED" in str(exc) or "Out of memory" in str(exc)


def train(cfg: RunConfig, out_dir: str | Path, resume: bool = False, progress: bool = True,
          system: System | None = None, tensorboard: bool | None = None) -> TrainResult:
    """Train (or resume) ``cfg`` in ``out_dir`` with the method ``cfg.method``; returns the final checkpoint.

    ``system``: a ``System`` object to train instead of building ``cfg.system``
    (see ``system_for_run`` for what the run directory records). Before anything is
    written: the directory rules (``check_run_dir``), the same game on resume, and the
    method's memory estimate against the machine's free memory. A fresh run that fails
    for lack of memory before its first checkpoint leaves nothing behind. ``tensorboard``:
    also write TensorBoard scalars to ``out/tensorboard`` (``madr.training.writers``); None
    keeps what the run did (a resumed run with that directory goes on writing it).
    """
    out = Path(out_dir)
    if tensorboard:
        try:
            require_tensorboard()
        except ImportError as exc:
            raise ConfigError(f"config error: {exc}") from None
    cfg, system = system_for_run(cfg, system)
    check_model_for_system(cfg, system)
    if not par.is_main_process():  # several processes: process 0 owns the directory, the others only read
        return _follower(cfg, system, out, resume, progress)
    saved, latest = check_run_dir(cfg, out, resume)
    if saved is not None:
        check_same_game(saved["meta"], system, out)
        if saved["step"] >= method_class(cfg.method).total_of(cfg):  # finished: nothing to do, nothing rewritten
            return TrainResult(out, saved["step"], float(saved["meta"].get("loss", float("nan"))),
                               float(saved["meta"].get("wall_s", 0.0)), latest, True, method_class(cfg.method).unit)
    need, free = method_class(cfg.method).memory_estimate(cfg, system), available_memory()
    if need and free and need > free:
        raise OutOfMemory(f"this run needs about {need / 2**30:.1f} GiB (estimated from the network, batch and "
                          f"datasets) but {free / 2**30:.1f} GiB are free; lower train.batch_size or model.width")
    try:
        method = method_class(cfg.method)(cfg, system)  # config problems surface here, before anything is written
    except Exception as exc:
        if _is_out_of_memory(exc):
            raise OutOfMemory(f"out of memory building the run ({str(exc).strip()[:160]}); lower model.width") from None
        raise
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out).acquire()
    try:
        remove_stale_temporaries(out)
        if tensorboard is None:
            tensorboard = resume and (out / TENSORBOARD_DIR).is_dir()
        return _run(method, cfg, system, out, resume, progress, saved, latest, tensorboard=tensorboard)
    except Exception as exc:
        if not _is_out_of_memory(exc):
            raise
        if not resume and not list_checkpoints(out):  # nothing worth keeping was written
            for name in ("config.yaml", "metrics.jsonl"):
                (out / name).unlink(missing_ok=True)
            lock.release()
            if created:
                shutil.rmtree(out, ignore_errors=True)
        first = (str(exc).strip().splitlines() or ["out of memory"])[0][:200]
        raise OutOfMemory(f"out of memory while training ({first}); lower train.batch_size or model.width") from None
    finally:
        lock.release()


def _follower(cfg, system, out, resume, progress) -> TrainResult:
    """Processes other than 0 of a ``jax.distributed`` run: the same loop, nothing written (see ``_run``)."""
    saved, latest = None, None
    if resume:
        latest, saved = newest_good_checkpoint(out)
        if latest is None:
            raise RunDirError(f"nothing to resume: {out} has no intact checkpoint_*.npz")
    return _run(method_class(cfg.method)(cfg, system), cfg, system, out, resume, False, saved, latest, write=False)


WINDOW = "loop.window."


def _run(method, cfg, system, out, resume, progress, saved, latest, write: bool = True,
         tensorboard: bool = False) -> TrainResult:
    start, prior_wall = 0, 0.0
    window: dict[str, list[float]] = {}
    if saved is not None:
        extra = saved["extra"]
        window = {k[len(WINDOW):]: [float(v) for v in a] for k, a in extra.items() if k.startswith(WINDOW)}
        try:
            method.restore({**saved, "extra": {k: a for k, a in extra.items() if not k.startswith(WINDOW)}})
        except (ValueError, KeyError, TypeError) as exc:  # a header that does not fit its arrays
            raise RunDirError(f"{latest}: the stored arrays do not fit the recorded config ({exc})") from None
        start = saved["step"]
        prior_wall = float(saved["meta"].get("wall_s", 0.0))
    metrics_path = open_run_dir(cfg, out, resume, start) if write else Path(os.devnull)
    meta = {"system": system.name, "objective": cfg.objective, "method": cfg.method, "madr_version": __version__,
            "backend": jax.default_backend(), "system_fingerprint": fingerprint(system)}
    bar = progress_bar(progress, method.total, start, method.unit, method.desc)
    t0 = time.perf_counter()
    last_ckpt = latest
    loss = float(saved["meta"].get("loss", float("nan"))) if saved is not None else float("nan")
    m: dict = {}
    try:
        with open_writers(out, metrics_path, tensorboard and write) as metrics:
            for k in range(start, method.total):
                for event in method.before(k, bar):
                    metrics.write(event)
                m = method.step(k)
                done = k + 1
                problem = method.divergence(m, done)
                if problem:
                    metrics.write({"step": done, "event": "diverged", "loss": str(m.get("loss"))})
                    where = last_ckpt.name if last_ckpt else "none written yet"
                    raise TrainingDiverged(f"{problem}; stopped without saving. Last good checkpoint: {where}. "
                                           f"{method.hint()}".rstrip())
                loss = m.get("loss", loss)
                for key, v in m.items():
                    window.setdefault(key, []).append(v)
                for event in method.after(done):
                    metrics.write(event)
                bar.update(1)
                bar.set_postfix(method.postfix(m), refresh=False)
                wall = prior_wall + time.perf_counter() - t0
                if done % method.log_every == 0 or done == method.total:
                    rec = {"step": done, **method.record(done, window, m), "wall_s": round(wall, 3)}
                    metrics.write(rec)
                    metrics.flush()
                    window = {}
                if done % method.checkpoint_every == 0 or done == method.total:
                    if not _all_finite(method.params):
                        raise TrainingDiverged(f"parameters became non-finite at {method.unit} {done}; not saved. "
                                               f"Last good checkpoint: {last_ckpt.name if last_ckpt else 'none'}")
                    extra = {**method.extra_arrays(),
                             **{WINDOW + key: np.asarray(v, np.float64) for key, v in window.items()}}
                    if write:
                        last_ckpt = save_checkpoint(
                            out, done, method.params, method.opt_state, cfg.to_dict(),
                            {**meta, "wall_s": wall, "loss": loss, **method.checkpoint_meta(done)},
                            keep=method.keep, extra=extra)
                    else:
                        last_ckpt = checkpoint_path(out, done)  # process 0 writes it
    finally:
        bar.close()
    wall = prior_wall + time.perf_counter() - t0
    summary = {"steps": method.total, "final_loss": loss, "wall_s": round(wall, 2), **method.summary(),
               "checkpoint": last_ckpt.name if last_ckpt else None,
               **{k: v for k, v in meta.items() if k != "system_fingerprint"}}
    if write:
        atomic_write_text(out / "summary.json", json_text(summary))
    return TrainResult(out, method.total, loss, wall, last_ckpt, unit=method.unit)


# ----- the hand-off ------------------------------------------------------------------------
def recorded_config(path: Path, saved: dict, run_dir: Path | None) -> RunConfig:
    """The config a checkpoint records, validated; for a run directory also its ``config.yaml``, which must
    say the same (``RunDirError`` naming the first difference)."""
    cfg = config_from_dict(saved["config"])
    if run_dir is not None and (run_dir / "config.yaml").is_file():
        from madr.training.config import load_yaml

        shown = config_from_dict(load_yaml(run_dir / "config.yaml"))
        if shown != cfg:
            raise RunDirError(f"{run_dir}: config.yaml and {path.name} disagree "
                              f"({config_diff(shown.to_dict(), cfg.to_dict())}); the run was changed by hand")
    return cfg


def load_value(path: str | Path, system: System | str | None = None):
    """Load a run directory (its newest checkpoint) or one checkpoint file. Reading a run runs no code.

    Returns the method's loaded form: a ``TrainedValue`` for the value methods,
    an ``ISAACSAgent`` for ISAACS (both with ``config``, ``system``, ``step``,
    ``meta`` and ``value(xs, taus)``). ``system``: a ``System`` object to use
    instead of building the config's, or a system spec the caller trusts, built
    with the run's ``system_params``; either must describe the run's game. With
    ``system=None`` the recorded system is built only if it is a name (built in,
    registered, or an installed entry point): an import path recorded in the
    file is refused, never imported (``madr.systems.registry.make_recorded_system``).
    """
    path = Path(path)
    if path.is_dir():
        ckpt, saved = newest_good_checkpoint(path)
        if ckpt is None:
            raise RunDirError(f"no {'intact ' if list_checkpoints(path) else ''}checkpoint found in {path}")
        run_dir = path
    elif path.is_file():
        try:
            saved = read_checkpoint(path)
        except CorruptCheckpoint as exc:
            raise RunDirError(str(exc)) from None
        ckpt, run_dir = path, None
    else:
        raise RunDirError(f"no checkpoint found at {path}")
    cfg = recorded_config(ckpt, saved, run_dir)
    if not isinstance(system, System):
        trusted = () if system is None else (system,)
        spec = cfg.system if system is None else system
        try:
            system = make_recorded_system(spec, cfg.system_params, str(path), trusted)
        except SystemSpecError as exc:
            raise RunDirError(str(exc)) from None
    check_same_game(saved["meta"], system, path)
    try:
        return method_class(cfg.method).load(saved, cfg, system)
    except (ValueError, KeyError, TypeError) as exc:  # a header that does not fit its arrays
        if isinstance(exc, ConfigError):
            raise
        raise RunDirError(f"{ckpt}: the stored arrays do not fit the recorded config ({exc})") from None
