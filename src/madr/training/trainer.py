"""DeepReach, with optional MPC supervision: the value-learning methods vanilla, mpc and madr.

Each step samples states uniformly in the system's sampling box and
times-to-go ``tau ~ U(0, tau_max(k))`` with the curriculum
``tau_max(k) = (1 + m) T * min(1, k / curriculum_steps)`` (``m = train.time_margin``,
default 0), and takes one Adam step on the HJI-VI residual loss (``madr.pde``),
plus, for ``mpc`` and ``madr``, an MPC loss on labels from ``madr.training.supervision`` once the first dataset
exists. Sampling keys are ``fold_in(PRNGKey(seed), k)``, so a run is a pure
function of its config: a resumed run reproduces an uninterrupted one bit for
bit on the same machine (datasets travel in the checkpoints).
``DeepReach`` is the method the run loop (``madr.training.run``) drives.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from madr import parallel as par
from madr.pde import hji_residual, pde_loss
from madr.systems import System, make_system
from madr.training import focus
from madr.training.checkpoint import restore_tree
from madr.training.config import ConfigError, RunConfig, TrainConfig, check_model_for_system
from madr.training.method import Method, RunDirError, TrainingDiverged, mpc_perspectives  # noqa: F401 (re-exported)
from madr.training.supervision import MPCSupervisor
from madr.value import ValueModel


def build_model(cfg: RunConfig, system: System | None = None) -> tuple[System, ValueModel]:
    """The system (``cfg.system`` unless given) and the value network ``cfg.model`` describes."""
    system = make_system(cfg.system, **cfg.system_params) if system is None else system
    m = cfg.model
    check_model_for_system(cfg, system)
    model = ValueModel.build(system, width=m.width, depth=m.depth, omega0=m.omega0, bc_scale=m.bc_scale,
                             sine_impl=m.sine, boundary_feature=m.boundary_feature,
                             reduction_feature=m.reduction_feature, objective=cfg.objective,
                             project=m.project)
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


def sample_batch(system: System, cfg: TrainConfig, step, mesh=None, value=None):
    """States in the sampling box and tau ~ U(0, tau_max(step)), from the step's own key; tau_max reaches
    ``(1 + cfg.time_margin) T``.

    ``train.collocation: uniform``: uniform states. ``boundary``: the same count picked from a
    larger uniform pool by ``madr.training.focus.near_boundary`` with ``value(xs, taus)``, the
    current network. With a ``mesh`` the batch (and the candidate pool, where its size divides)
    is split along it; the values do not depend on the split (JAX's partitionable threefry).
    """
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), step)
    kx, kt = jax.random.split(key)
    tau_max = curriculum_tau_max(step, cfg.curriculum_steps, system.horizon * (1.0 + cfg.time_margin))
    if cfg.collocation == "uniform":
        xs = par.shard_batch(system.sample_states(kx, cfg.batch_size), mesh)
        taus = par.shard_batch(jax.random.uniform(kt, (cfg.batch_size,)), mesh) * tau_max
        return xs, taus, tau_max
    n = focus.pool_size(cfg.batch_size, cfg.collocation_pool, cfg.collocation_uniform_share)
    split = (lambda a: par.shard_batch(a, mesh)) if n % par.size(mesh) == 0 else (lambda a: a)
    xs = split(system.sample_states(kx, n))
    taus = split(jax.random.uniform(kt, (n,))) * tau_max
    idx = focus.near_boundary(jax.random.fold_in(key, 2), value(xs, taus), cfg.batch_size, cfg.collocation_band,
                              cfg.collocation_uniform_share)
    return par.shard_batch(xs[idx], mesh), par.shard_batch(taus[idx], mesh), tau_max


def make_loss(model: ValueModel, objective: str, kind: str) -> Callable:
    def loss(params, xs, taus):
        v, dvdtau, dvdx = model.value_and_grads(params, xs, taus)
        res = hji_residual(model.system, objective, xs, v, dvdtau, dvdx)
        return pde_loss(res, kind)
    return loss


def nonfinite_dynamics(system, n: int = 4096, seed: int = 0) -> str | None:
    """Where ``l``, ``f``, ``g`` or ``w`` is not finite at ``n`` uniform states of the sampling box, in words;
    None if they are finite at all of them."""
    xs = system.sample_states(jax.random.PRNGKey(seed), n)
    ok = np.asarray(system.batch_finite(xs))
    if ok.all():
        return None
    x = np.asarray(xs[int(np.argmin(ok))]).round(4).tolist()
    return f"l, f, g or w is NaN or infinite at {int((~ok).sum())} of {n} sampled states (e.g. x = {x})"


def make_train_step(cfg: RunConfig, model: ValueModel, optimizer: optax.GradientTransformation, mesh=None):
    """Compiled ``step(params, opt_state, k) -> (params, opt_state, metrics)``.

    With a ``mesh`` (``madr.parallel``) the batch is split across its devices, everything
    else replicated; XLA reduces the gradients. Without one: a plain ``jax.jit``.
    """
    loss_fn = make_loss(model, cfg.objective, cfg.train.pde_loss)
    schedule = learning_rate_schedule(cfg.train)

    def step(params, opt_state, k):
        xs, taus, tau_max = sample_batch(model.system, cfg.train, k, mesh, partial(model.batch_value, params))
        loss, grads = jax.value_and_grad(loss_fn)(params, xs, taus)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, {"loss": loss, "pde_loss": loss, "tau_max": tau_max, "lr": schedule(k)}

    return par.jit(step, mesh, 3)


def global_norm(tree):
    return jnp.sqrt(sum(jnp.sum(x**2) for x in jax.tree_util.tree_leaves(tree)))


def mpc_loss_key(seed: int, k):
    """The key of step ``k``'s MPC-label batch (training and refinement draw it the same way)."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), 7_000_003), k)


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
        xs, taus, tau_max = sample_batch(model.system, cfg.train, k, mesh, partial(model.batch_value, params))
        l_pde, g_pde = jax.value_and_grad(loss_fn)(params, xs, taus)
        l_mpc, g_mpc = jax.value_and_grad(supervisor.loss)(params, data, mpc_loss_key(cfg.train.seed, k))
        if m.balance == "gradnorm":
            lam = m.weight * global_norm(g_pde) / (global_norm(g_mpc) + 1e-12)
        else:
            lam = jnp.asarray(m.weight, l_pde.dtype)
        grads = jax.tree_util.tree_map(lambda a, b: a + lam * b, g_pde, g_mpc)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, {"loss": l_pde + lam * l_mpc, "pde_loss": l_pde, "mpc_loss": l_mpc,
                                   "lambda": lam, "tau_max": tau_max, "lr": schedule(k)}

    return par.jit(step, mesh, 4)


def training_mesh(cfg: RunConfig):
    """The run's device mesh (``train.devices``), None for one device; checks the batch sizes divide."""
    try:
        mesh = par.make_mesh(cfg.train.devices)
        batches = {"train.batch_size": cfg.train.batch_size}
        if mpc_perspectives(cfg.method):
            batches["mpc.batch_size"] = cfg.mpc.batch_size
        par.check_divisible(mesh, **batches)
    except ValueError as exc:
        raise ConfigError(f"config error: {exc}") from None
    return mesh


class DeepReach(Method):
    """The run loop's view of vanilla / mpc / madr training (one Adam step per iteration)."""

    unit = "step"

    def __init__(self, cfg: RunConfig, system: System):
        super().__init__(cfg, system)
        tc = cfg.train
        self.total, self.log_every, self.checkpoint_every, self.keep = (
            tc.steps, tc.log_every, tc.checkpoint_every, tc.keep_checkpoints)
        self.model = build_model(cfg, system)[1].fitted  # project: read trains the raw value
        self.mesh = training_mesh(cfg)
        optimizer = make_optimizer(tc)
        self.params = self.model.init(jax.random.PRNGKey(tc.seed))
        self.opt_state = optimizer.init(self.params)
        self.supervisor = MPCSupervisor(cfg, self.model, self.mesh)
        self._step = make_train_step(cfg, self.model, optimizer, self.mesh)
        self._sup_step = make_supervised_step(cfg, self.model, optimizer, self.supervisor, self.mesh) \
            if self.supervisor.active else None
        self.datasets = 0
        self._place()

    def _place(self):  # replicated on the mesh (a no-op on one device)
        self.params, self.opt_state = par.put((self.params, self.opt_state), self.mesh)

    @staticmethod
    def total_of(cfg: RunConfig) -> int:
        return cfg.train.steps

    @staticmethod
    def memory_estimate(cfg: RunConfig, system: System) -> int:
        """Peak bytes of a step plus state: XLA's temporaries for the HJI step measure 4.3 x
        batch x width x (depth + 1) float32 on CPU (3 x 512 and 3 x 256, several systems; we use 5 x),
        the candidate pool's forward pass (``train.collocation: boundary``),
        parameters with Adam's moments and a gradient (4 copies), and the label buffers (MPC methods)."""
        m, t = cfg.model, cfg.train
        step = 5 * t.batch_size * m.width * (m.depth + 1) * 4
        if t.collocation == "boundary":  # one forward pass over the candidate pool (two live layers)
            step += 2 * focus.pool_size(t.batch_size, t.collocation_pool, t.collocation_uniform_share) * m.width * 4
        n_in = ValueModel.input_dim(system, m.boundary_feature, m.reduction_feature)
        n_params = (n_in + 1) * m.width + m.depth * (m.width + 1) * m.width + m.width + 1
        labels = 0
        if mpc_perspectives(cfg.method):
            per = cfg.mpc.horizon_steps + 1 if cfg.mpc.trajectory_labels else 1
            labels = 2 * 2 * cfg.mpc.dataset_size * per * (system.state_dim + 2) * 4
        return int(step + 16 * n_params + labels)

    def restore(self, saved: dict) -> None:
        self.params = restore_tree(self.params, saved["params"], "params")
        self.opt_state = restore_tree(self.opt_state, saved["opt"], "optimiser state")
        self.supervisor.restore(saved["extra"])
        self.supervisor.generation_s = float(saved["meta"].get("mpc_gen_s", 0.0))
        self.datasets = sum(1 for s_ in self.supervisor.schedule if s_ < saved["step"])
        self._place()

    def before(self, k: int, bar) -> list[dict]:
        sup = self.supervisor
        if k not in sup.schedule:
            return []
        tau = sup.schedule[k]
        bar.set_description(f"train (MPC data at tau={tau:.2f}s)")
        event = sup.generate(self.params, k, tau, progress=lambda p, done, n: bar.set_description(
            f"train (MPC {p} labels {done}/{n} at tau={tau:.2f}s)"))
        self.datasets += 1
        bar.set_description("train")
        return [event]

    def step(self, k: int) -> dict:
        kk = jnp.asarray(k, jnp.int32)
        if self.supervisor.data is not None:
            self.params, self.opt_state, m = self._sup_step(self.params, self.opt_state, kk, self.supervisor.data)
        else:
            self.params, self.opt_state, m = self._step(self.params, self.opt_state, kk)
        return {key: float(v) for key, v in m.items()}

    def hint(self) -> str:
        bad = nonfinite_dynamics(self.system)
        if bad:
            return (f"The system itself is not finite: {bad}; fix its dynamics or failure function (train.lr "
                    f"cannot help).")
        return f"Try a lower train.lr (now {self.cfg.train.lr:g}) or a smaller model.omega0."

    def record(self, done: int, window: dict, m: dict) -> dict:
        rec = {"loss": float(np.mean(window["loss"])), "loss_last": m["loss"], "pde_loss": m["pde_loss"],
               "tau_max": m["tau_max"], "lr": m["lr"]}
        if "mpc_loss" in m:
            rec.update(mpc_loss=m["mpc_loss"], mpc_lambda=m["lambda"])
        if self.supervisor.active:
            rec["mpc_gen_s"] = round(self.supervisor.generation_s, 3)
        return rec

    def postfix(self, m: dict) -> dict:
        post = {"loss": f"{m['loss']:.3e}"}
        if self.supervisor.active:
            post["pde"] = f"{m['pde_loss']:.3e}"
            post["mpc"] = f"{m['mpc_loss']:.3e}" if "mpc_loss" in m else "-"
            post["data"] = self.datasets
        post["tau"] = f"{m['tau_max']:.2f}/{self.system.horizon:g}s"
        return post

    def checkpoint_meta(self, done: int) -> dict:
        devices = {"devices": par.size(self.mesh)} if self.mesh is not None else {}
        return {"mpc_gen_s": self.supervisor.generation_s, **devices}

    def extra_arrays(self) -> dict:
        return self.supervisor.state_arrays()

    def summary(self) -> dict:
        devices = {"devices": par.size(self.mesh)} if self.mesh is not None else {}
        return {"mpc_generation_s": round(self.supervisor.generation_s, 2), "datasets": self.datasets, **devices}

    @staticmethod
    def load(saved: dict, cfg: RunConfig, system: System) -> "TrainedValue":
        _, model = build_model(cfg, system)
        params = restore_tree(model.init(jax.random.PRNGKey(0)), saved["params"], "params")
        return TrainedValue(cfg, system, model, params, saved["step"], saved["meta"])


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
