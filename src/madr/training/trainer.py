"""One trainer for every value-learning method: vanilla, mpc and madr.

Each step samples states uniformly in the system's sampling box and
times-to-go ``tau ~ U(0, tau_max(k))`` with the curriculum
``tau_max(k) = T * min(1, k / curriculum_steps)``, and takes one Adam step on
the HJI-VI residual loss (``madr.pde``), plus, for ``mpc`` and ``madr``, an
MPC loss on labels from ``madr.training.supervision`` once the first dataset
exists. Sampling keys are ``fold_in(PRNGKey(seed), k)``, so a run is a pure
function of its config: a resumed run reproduces an uninterrupted one bit for
bit on the same machine (datasets travel in the checkpoints).
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from madr import __version__
from madr import parallel as par
from madr.pde import hji_residual, pde_loss
from madr.systems import System, make_system
from madr.training.checkpoint import (
    checkpoint_path, latest_checkpoint, read_checkpoint, restore_tree, save_checkpoint,
)
from madr.training.config import (
    MPC_PERSPECTIVES, ConfigError, RunConfig, TrainConfig, config_from_dict, save_config,
)
from madr.training.supervision import MPCSupervisor
from madr.value import ValueModel


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint is kept."""


class RunDirError(RuntimeError):
    """The run directory does not fit the request (existing run without --resume, nothing to resume...)."""


def build_model(cfg: RunConfig) -> tuple[System, ValueModel]:
    system = make_system(cfg.system, **cfg.system_params)
    m = cfg.model
    model = ValueModel.build(system, width=m.width, depth=m.depth, omega0=m.omega0, bc_scale=m.bc_scale, sine_impl=m.sine)
    return system, model


def learning_rate_schedule(cfg: TrainConfig) -> optax.Schedule:
    final = cfg.lr * cfg.lr_final_fraction
    if cfg.lr_decay == "none":
        return optax.constant_schedule(cfg.lr)
    if cfg.lr_decay == "cosine":
        return optax.cosine_decay_schedule(cfg.lr, cfg.steps, alpha=cfg.lr_final_fraction)
    return optax.linear_schedule(cfg.lr, final, cfg.steps)


def make_optimizer(cfg: TrainConfig) -> optax.GradientTransformation:
    return optax.adam(learning_rate_schedule(cfg))


def curriculum_tau_max(step, curriculum_steps: int, horizon: float):
    """tau_max(k) = T * min(1, k / curriculum_steps) (seconds of time-to-go)."""
    return horizon * jnp.minimum(1.0, step / curriculum_steps)


def sample_batch(system: System, cfg: TrainConfig, step, mesh=None):
    """States uniform in the sampling box and tau ~ U(0, tau_max(step)), from the step's own key.

    With a ``mesh`` the batch is split along it; the values do not depend on the split
    (JAX's partitionable threefry).
    """
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), step)
    kx, kt = jax.random.split(key)
    xs = par.shard_batch(system.sample_states(kx, cfg.batch_size), mesh)
    tau_max = curriculum_tau_max(step, cfg.curriculum_steps, system.horizon)
    taus = par.shard_batch(jax.random.uniform(kt, (cfg.batch_size,)), mesh) * tau_max
    return xs, taus, tau_max


def make_loss(model: ValueModel, objective: str, kind: str) -> Callable:
    def loss(params, xs, taus):
        v, dvdtau, dvdx = model.value_and_grads(params, xs, taus)
        res = hji_residual(model.system, objective, xs, v, dvdtau, dvdx)
        return pde_loss(res, kind)
    return loss


def make_train_step(cfg: RunConfig, model: ValueModel, optimizer: optax.GradientTransformation, mesh=None):
    """Compiled ``step(params, opt_state, k) -> (params, opt_state, metrics)``.

    With a ``mesh`` (``madr.parallel``) the batch is split across its devices, everything
    else replicated; XLA reduces the gradients. Without one: a plain ``jax.jit``.
    """
    loss_fn = make_loss(model, cfg.objective, cfg.train.pde_loss)
    schedule = learning_rate_schedule(cfg.train)

    def step(params, opt_state, k):
        xs, taus, tau_max = sample_batch(model.system, cfg.train, k, mesh)
        loss, grads = jax.value_and_grad(loss_fn)(params, xs, taus)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, {"loss": loss, "pde_loss": loss, "tau_max": tau_max, "lr": schedule(k)}

    return par.jit(step, mesh, 3)


def _global_norm(tree):
    return jnp.sqrt(sum(jnp.sum(x**2) for x in jax.tree_util.tree_leaves(tree)))


def make_supervised_step(cfg: RunConfig, model: ValueModel, optimizer: optax.GradientTransformation, supervisor,
                         mesh=None):
    """Compiled ``step(params, opt_state, k, data)``: PDE loss + lambda * MPC loss.

    lambda = ``mpc.weight`` (fixed) or ``mpc.weight * |grad PDE| / |grad MPC|``
    (gradnorm, computed from the two gradients the step needs anyway). With a ``mesh``
    both batches are split across it (the label buffers ``data`` stay replicated).
    """
    loss_fn = make_loss(model, cfg.objective, cfg.train.pde_loss)
    schedule = learning_rate_schedule(cfg.train)
    m = cfg.mpc

    def step(params, opt_state, k, data):
        xs, taus, tau_max = sample_batch(model.system, cfg.train, k, mesh)
        l_pde, g_pde = jax.value_and_grad(loss_fn)(params, xs, taus)
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(cfg.train.seed), 7_000_003), k)
        l_mpc, g_mpc = jax.value_and_grad(supervisor.loss)(params, data, key)
        if m.balance == "gradnorm":
            lam = m.weight * _global_norm(g_pde) / (_global_norm(g_mpc) + 1e-12)
        else:
            lam = jnp.asarray(m.weight, l_pde.dtype)
        grads = jax.tree_util.tree_map(lambda a, b: a + lam * b, g_pde, g_mpc)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, {"loss": l_pde + lam * l_mpc, "pde_loss": l_pde, "mpc_loss": l_mpc,
                                   "lambda": lam, "tau_max": tau_max, "lr": schedule(k)}

    return par.jit(step, mesh, 4)


def _all_finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree))


def _trim_metrics(path: Path, last_step: int) -> None:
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


@dataclass
class TrainResult:
    run_dir: Path
    steps: int
    final_loss: float
    wall_s: float
    checkpoint: Path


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
            diff = _config_diff(saved_cfg.to_dict(), cfg.to_dict())
            raise RunDirError(f"--resume continues the run's own config; these differ: {diff}")
        return saved, latest
    if latest is not None:
        raise RunDirError(f"{out} already holds a run ({latest.name}); pass --resume to continue it or choose a new --out")
    return None, None


def open_run_dir(cfg: RunConfig, out: Path, resume: bool, start: int) -> Path:
    """Create ``out``, write ``config.yaml``, and trim (resume from ``start``) or clear ``metrics.jsonl``."""
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    metrics_path = out / "metrics.jsonl"
    if resume:
        _trim_metrics(metrics_path, start)
    elif metrics_path.exists():
        metrics_path.unlink()
    return metrics_path


def save_finite_checkpoint(out: Path, step: int, params, opt_state, cfg: RunConfig, meta: dict, extra: dict,
                           last: Path | None, bar, unit: str = "step") -> Path:
    """Write ``checkpoint_<step>.npz`` unless ``params`` hold a NaN/inf: then close ``bar`` and raise
    ``TrainingDiverged`` naming the last good checkpoint (nothing non-finite is ever saved)."""
    if not _all_finite(params):
        bar.close()
        raise TrainingDiverged(f"parameters became non-finite at {unit} {step}; not saved. "
                               f"Last good checkpoint: {last.name if last else 'none'}")
    if not par.is_main_process():
        return checkpoint_path(out, step)  # process 0 writes it
    return save_checkpoint(out, step, params, opt_state, cfg.to_dict(), meta, keep=cfg.train.keep_checkpoints,
                           extra=extra)


def training_mesh(cfg: RunConfig):
    """The run's device mesh (``train.devices``), None for one device; checks the batch sizes divide."""
    try:
        mesh = par.make_mesh(cfg.train.devices)
        batches = {"train.batch_size": cfg.train.batch_size}
        if MPC_PERSPECTIVES[cfg.method]:
            batches["mpc.batch_size"] = cfg.mpc.batch_size
        par.check_divisible(mesh, **batches)
    except ValueError as exc:
        raise ConfigError(f"config error: {exc}") from None
    return mesh


def train(cfg: RunConfig, out_dir: str | Path, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train (or resume) a run in ``out_dir``; returns where the final checkpoint is.

    ``method: isaacs`` runs the adversarial actor-critic baseline (``madr.baselines.isaacs``) instead.
    """
    if cfg.method == "isaacs":
        from madr.baselines.isaacs import train_isaacs

        if jax.process_count() > 1:
            raise ConfigError("config error: method isaacs runs in one process on one device (no jax.distributed)")

        return train_isaacs(cfg, out_dir, resume=resume, progress=progress)
    out = Path(out_dir)
    saved, latest = check_run_dir(cfg, out, resume)

    system, model = build_model(cfg)
    mesh = training_mesh(cfg)
    optimizer = make_optimizer(cfg.train)
    params = model.init(jax.random.PRNGKey(cfg.train.seed))
    opt_state = optimizer.init(params)
    supervisor = MPCSupervisor(cfg, model, mesh)
    start = 0
    prior_wall = 0.0
    if resume:
        params = restore_tree(params, saved["params"], "params")
        opt_state = restore_tree(opt_state, saved["opt"], "optimiser state")
        supervisor.restore(saved["extra"])
        start = saved["step"]
        prior_wall = float(saved["meta"].get("wall_s", 0.0))
        supervisor.generation_s = float(saved["meta"].get("mpc_gen_s", 0.0))
    params, opt_state = par.put((params, opt_state), mesh)  # replicated on the mesh (no-op on one device)

    writer = par.is_main_process()
    metrics_path = open_run_dir(cfg, out, resume, start) if writer else Path(os.devnull)

    tc = cfg.train
    meta = {"system": system.name, "objective": cfg.objective, "method": cfg.method, "madr_version": __version__,
            "backend": jax.default_backend(), **({"devices": par.size(mesh)} if mesh is not None else {})}
    step_fn = make_train_step(cfg, model, optimizer, mesh)
    sup_step = make_supervised_step(cfg, model, optimizer, supervisor, mesh) if supervisor.active else None
    n_datasets = sum(1 for s_ in supervisor.schedule if s_ < start)
    bar = _progress(progress and writer, tc.steps, start)
    t0 = time.perf_counter()
    window: list[float] = []
    last_ckpt = latest
    loss_value = float("nan")
    with open(metrics_path, "a") as metrics:
        for k in range(start, tc.steps):
            if k in supervisor.schedule:
                bar.set_description(f"train (MPC data at tau={supervisor.schedule[k]:.2f}s)")
                event = supervisor.generate(params, k, supervisor.schedule[k])
                metrics.write(json.dumps(event) + "\n")
                n_datasets += 1
                bar.set_description("train")
            kk = jnp.asarray(k, jnp.int32)
            if supervisor.data is not None:
                params, opt_state, m = sup_step(params, opt_state, kk, supervisor.data)
            else:
                params, opt_state, m = step_fn(params, opt_state, kk)
            loss_value = float(m["loss"])
            done = k + 1
            if not math.isfinite(loss_value):
                metrics.write(json.dumps({"step": done, "event": "diverged", "loss": str(loss_value)}) + "\n")
                bar.close()
                where = last_ckpt.name if last_ckpt else "none written yet"
                raise TrainingDiverged(
                    f"loss became {loss_value} at step {done}; stopped without saving. Last good checkpoint: {where}. "
                    f"Try a lower train.lr (now {tc.lr:g}) or a smaller model.omega0."
                )
            window.append(loss_value)
            tau_max = float(m["tau_max"])
            bar.update(1)
            post = {"loss": f"{loss_value:.3e}"}
            if supervisor.active:
                post["pde"] = f"{float(m['pde_loss']):.3e}"
                post["mpc"] = f"{float(m['mpc_loss']):.3e}" if "mpc_loss" in m else "-"
                post["data"] = n_datasets
            post["tau"] = f"{tau_max:.2f}/{system.horizon:g}s"
            bar.set_postfix(post, refresh=False)
            wall = prior_wall + time.perf_counter() - t0
            if done % tc.log_every == 0 or done == tc.steps:
                rec = {"step": done, "loss": float(np.mean(window)), "loss_last": loss_value,
                       "pde_loss": float(m["pde_loss"]), "tau_max": tau_max, "lr": float(m["lr"]),
                       "wall_s": round(wall, 3)}
                if "mpc_loss" in m:
                    rec.update(mpc_loss=float(m["mpc_loss"]), mpc_lambda=float(m["lambda"]))
                if supervisor.active:
                    rec["mpc_gen_s"] = round(supervisor.generation_s, 3)
                metrics.write(json.dumps(rec) + "\n")
                metrics.flush()
                window = []
            if done % tc.checkpoint_every == 0 or done == tc.steps:
                last_ckpt = save_finite_checkpoint(
                    out, done, params, opt_state, cfg, {**meta, "wall_s": wall, "loss": loss_value,
                                                        "mpc_gen_s": supervisor.generation_s},
                    supervisor.state_arrays(), last_ckpt, bar)
    bar.close()
    wall = prior_wall + time.perf_counter() - t0
    summary = {"steps": tc.steps, "final_loss": loss_value, "wall_s": round(wall, 2),
               "mpc_generation_s": round(supervisor.generation_s, 2), "datasets": n_datasets,
               "checkpoint": last_ckpt.name if last_ckpt else None, **meta}
    if writer:
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return TrainResult(out, tc.steps, loss_value, wall, last_ckpt)


def _config_diff(a: dict, b: dict, prefix: str = "") -> str:
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            sub = _config_diff(va, vb, f"{prefix}{key}.")
            if sub:
                out.append(sub)
        elif va != vb:
            out.append(f"{prefix}{key}: run has {va!r}, asked {vb!r}")
    return "; ".join(out)


def _progress(enabled: bool, total: int, initial: int):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit="step", dynamic_ncols=True,
                desc="train", smoothing=0.05)


@dataclass
class TrainedValue:
    """A learned value loaded from a checkpoint: the hand-off to policies and evaluation."""

    config: RunConfig
    system: System
    model: ValueModel
    params: list
    step: int
    meta: dict

    def value(self, xs, taus):
        return self.model.batch_value(self.params, jnp.asarray(xs), jnp.asarray(taus))

    def value_and_grads(self, xs, taus):
        return self.model.value_and_grads(self.params, jnp.asarray(xs), jnp.asarray(taus))


def load_value(path: str | Path):
    """Load a run directory (its newest checkpoint) or one checkpoint file.

    Returns a ``TrainedValue``, or for an ISAACS run a ``madr.baselines.isaacs.ISAACSAgent`` (same
    ``config``, ``system``, ``step``, ``meta`` and ``value(xs, taus)``; players through ``policy(side)``).
    """
    path = Path(path)
    ckpt = latest_checkpoint(path) if path.is_dir() else path
    if ckpt is None or not ckpt.exists():
        raise RunDirError(f"no checkpoint found at {path}")
    saved = read_checkpoint(ckpt)
    cfg = config_from_dict(saved["config"])
    if cfg.method == "isaacs":
        from madr.baselines.isaacs import load_isaacs

        return load_isaacs(saved)
    system, model = build_model(cfg)
    params = restore_tree(model.init(jax.random.PRNGKey(0)), saved["params"], "params")
    return TrainedValue(cfg, system, model, params, saved["step"], saved["meta"])
