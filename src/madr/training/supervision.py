"""MPC supervision for training (paper section III-B, after Feng et al.).

* ``dataset_schedule``: the steps at which datasets are (re)generated and the
  curriculum time-to-go each one uses;
* ``MPCSupervisor``: builds the MPC for each perspective of a method,
  generates datasets into fixed-capacity buffers (one compiled shape for the
  whole run), and defines the MPC loss on a batch of labels.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from madr import parallel as par
from madr.mpc import MPC, generate_dataset, uniform_starts
from madr.training import focus
from madr.training.config import MPCConfig, RunConfig, TrainConfig
from madr.training.method import mpc_perspectives
from madr.value import ValueModel


def dataset_schedule(train: TrainConfig, mpc: MPCConfig, horizon: float) -> list[tuple[int, float]]:
    """[(step, tau_c)]: a dataset before training step ``step`` with curriculum time-to-go ``tau_c``.

    The first comes at ``mpc.start_step``; then one each time
    ``tau_max(k) = T min(1, k / curriculum_steps)`` has grown by ``refresh_tau``
    since the last; after the curriculum, every ``finetune_refresh_every``
    steps if that is > 0.
    """
    out: list[tuple[int, float]] = []
    if mpc.start_step >= train.steps:
        return out
    tau = lambda k: horizon * min(1.0, k / train.curriculum_steps)
    last = None
    for k in range(mpc.start_step, min(train.steps, train.curriculum_steps + 1)):
        t = tau(k)
        if last is None or t >= last + mpc.refresh_tau - 1e-9:
            out.append((k, t))
            last = t
    if mpc.finetune_refresh_every > 0:
        first = max(train.curriculum_steps, mpc.start_step)
        for k in range(first, train.steps, mpc.finetune_refresh_every):
            if not out or k > out[-1][0]:
                out.append((k, horizon))
    return out


def label_error(v, label, perspective: str, kind: str = "regression"):
    """The part of ``v - label`` the MPC loss penalises.

    ``regression`` (paper): all of it. ``hinge``: a control-perspective label best-responds to a
    fixed disturbance, so it bounds V from above, and only ``v > label`` is an error; a
    disturbance-perspective label bounds V from below, and only ``v < label`` is.
    """
    err = v - label
    if kind == "regression":
        return err
    return jnp.maximum(err, 0.0) if perspective == "control" else jnp.minimum(err, 0.0)


class MPCSupervisor:
    """Datasets and loss for the perspectives of ``cfg.method`` (none for vanilla).

    With a ``mesh`` (``madr.parallel``) each dataset's start states are split across its
    devices, the labels gathered into replicated buffers, and the loss's label batch split.
    """

    def __init__(self, cfg: RunConfig, model: ValueModel, mesh=None):
        self.cfg = cfg
        self.model = model
        self.mesh = mesh
        m = cfg.mpc
        self.perspectives = mpc_perspectives(cfg.method)
        self.mpcs = {
            p: MPC(model.system, model.value, perspective=p, objective=cfg.objective, samples=m.samples,
                   iterations=m.iterations, horizon_steps=m.horizon_steps, dt=m.dt, integrator=m.integrator,
                   mode=m.mode, temperature=m.temperature, std_decay=m.std_decay, opponent_time=m.opponent_time,
                   trajectory_labels=m.trajectory_labels, warm_start=m.warm_start)
            for p in self.perspectives
        }
        self.capacity = m.dataset_size * (m.horizon_steps + 1 if m.trajectory_labels else 1)
        self.schedule = dict(dataset_schedule(cfg.train, m, model.system.horizon)) if self.perspectives else {}
        self.data: dict[str, tuple] | None = None
        self.generation_s = 0.0
        self._pool_value = jax.jit(model.batch_value)

    @property
    def active(self) -> bool:
        return bool(self.perspectives)

    def generate(self, params, step: int, tau_c: float, progress=None) -> dict:
        """Fresh datasets from the current network; returns a summary for the metrics log.
        ``progress(perspective, done, total)`` follows the labelling, chunk by chunk."""
        t0 = time.perf_counter()
        data, counts = {}, {}
        for i, (p, mpc) in enumerate(self.mpcs.items()):
            key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(self.cfg.train.seed), 1_000_003), step * 8 + i)
            n = self.cfg.mpc.dataset_size
            d = generate_dataset(mpc, params, key, n, tau_c, tau_c, self.cfg.mpc.chunk, mesh=self.mesh,
                                 starts=self.starts(params, key, tau_c),
                                 progress=None if progress is None else lambda done, p=p, n=n: progress(p, done, n))
            data[p] = self._pad(d)
            counts[p] = int(d["values"].size)
        jax.block_until_ready(data)
        self.data = data
        dt = time.perf_counter() - t0
        self.generation_s += dt
        return {"step": step, "event": "dataset", "tau_c": round(tau_c, 6), "labels": counts, "gen_s": round(dt, 3)}

    def starts(self, params, key, tau_c: float):
        """MPC start states: None (``generate_dataset``'s uniform ones) or, for ``mpc.start_states:
        boundary``, ``dataset_size`` of a uniform pool picked near the network's zero level set, each
        candidate's value taken at its own time-to-go (``madr.training.focus``)."""
        m = self.cfg.mpc
        if m.start_states == "uniform":
            return None
        n = focus.pool_size(m.dataset_size, m.start_pool, m.start_uniform_share)
        k_pool, k_t, k_pick = jax.random.split(jax.random.fold_in(key, 5), 3)
        x0, tau0 = uniform_starts(self.model.system, (k_pool, k_t), n, tau_c, m.dt)
        values = self._pool_value(params, x0, tau0)
        idx = focus.near_boundary(k_pick, values, m.dataset_size, m.start_band, m.start_uniform_share)
        return x0[idx], tau0[idx]

    def _pad(self, d: dict) -> tuple:
        n = d["values"].size
        cap = self.capacity
        xs = np.zeros((cap, self.model.system.state_dim), np.float32)
        taus = np.zeros(cap, np.float32)
        vals = np.zeros(cap, np.float32)
        xs[:n], taus[:n], vals[:n] = d["xs"], d["taus"], d["values"]
        if self.mesh is not None:
            return par.put((xs, taus, vals, np.asarray(max(n, 1), np.int32)), self.mesh)
        return (jnp.asarray(xs), jnp.asarray(taus), jnp.asarray(vals), jnp.asarray(max(n, 1), jnp.int32))

    # ----- checkpoint state ------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        if not self.data:
            return {}
        out = {}
        for p, (xs, taus, vals, count) in self.data.items():
            out.update({f"{p}.xs": xs, f"{p}.taus": taus, f"{p}.values": vals, f"{p}.count": count})
        return {k: np.asarray(v) for k, v in out.items()}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        if not arrays:
            return
        self.data = {p: tuple(jnp.asarray(arrays[f"{p}.{k}"]) for k in ("xs", "taus", "values", "count"))
                     for p in self.perspectives}
        self.data = par.put(self.data, self.mesh)

    # ----- loss -----------------------------------------------------------
    def loss(self, params, data: dict, key):
        """Sum over perspectives of the mean |label_error| (or squared) on ``mpc.batch_size`` labels each."""
        total = 0.0
        for i, p in enumerate(self.perspectives):
            xs, taus, vals, count = data[p]
            u = jax.random.uniform(jax.random.fold_in(key, i), (self.cfg.mpc.batch_size,))
            idx = par.shard_batch(jnp.minimum((u * count).astype(jnp.int32), count - 1), self.mesh)
            err = label_error(self.model.batch_value(params, xs[idx], taus[idx]), vals[idx], p,
                              self.cfg.mpc.label_loss)
            total = total + (jnp.mean(jnp.abs(err)) if self.cfg.mpc.loss == "l1" else jnp.mean(err**2))
        return total
