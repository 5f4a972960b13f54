"""The ceiling for MPC labels at a budget: DeepReach with *exact* value labels from the grid.

    .venv/bin/python benchmarks/oracle_labels.py --grid runs/grid_dubins_101.npz [--preset quick] [--seeds 0]

On ``dubins6d_nowalls`` (the relative game's value is exact there, so the 101-point grid is ground
truth everywhere), trains the preset's network for the preset's steps three ways, same seed:
``pde`` (vanilla), ``pde+oracle`` (PDE loss + mean |V - V_DP| on 2,048 uniform label points per step,
lambda 1, the MPC loss's shape with perfect labels) and ``oracle`` (labels only). If ``pde+oracle``
is far above ``pde``, better labels can pay at this budget; if both sit at the same IOU, the network
and steps, not the labels, are the limit. Labels at one stored grid time per step, drawn uniformly
among those <= the curriculum's tau_max. The run's game (no walls) differs from the grid's record
(dubins6d), so the slice metrics are computed here directly (``set_metrics``), not by ``brt_metrics``,
which would rightly refuse the pair.
"""
from __future__ import annotations

import argparse
import time
from functools import partial

import jax
import jax.numpy as jnp
import optax

from madr.batching import map_chunks
from madr.evaluate.brt import set_metrics
from madr.grid import GridSolution, lifted_value
from madr.training.config import apply_overrides, load_preset, steps_overrides
from madr.training.trainer import build_model, make_loss, make_optimizer, sample_batch


def train_one(cfg, grid: GridSolution, mode: str, label_batch: int = 2048, system=None, progress=None,
              label_pool: int | None = None):
    """Train ``cfg``'s network for ``cfg.train.steps`` steps in ``mode`` (``pde``, ``pde+oracle``, ``oracle``).

    The PDE part is the trainer's vanilla step (``sample_batch`` with the run's collocation, the same
    initialisation and optimiser). The oracle part is mean |V - V_grid| on ``label_batch`` uniform states
    at one stored grid time per step, drawn uniformly among those <= the curriculum's tau_max; the grid's
    values enter the compiled step as an argument (not a constant). ``system``: the game to train (default
    ``cfg.system``); states are lifted through its ``reduction()`` when it has one. ``progress(k)`` is
    called every 1,000 steps. ``label_pool``: instead of fresh states, labels from a fixed pool of that many
    (state, stored time) pairs drawn once (uniform states, uniform stored times; the pairs with a time above
    tau_max are masked), the sparse coverage of a fixed label dataset. Returns ``(system, model, params,
    wall_s, final_loss)``."""
    system, model = build_model(cfg, system)
    tc = cfg.train
    optimizer = make_optimizer(tc)
    params = model.init(jax.random.PRNGKey(tc.seed))
    opt_state = optimizer.init(params)
    pde = make_loss(model, cfg.objective, tc.pde_loss)
    values = jnp.asarray(grid.values)
    taus = jnp.asarray(grid.taus, jnp.float32)
    red = system.reduction()
    lift = (lambda x: x) if red is None else red.lift

    if label_pool:
        kx, ki = jax.random.split(jax.random.PRNGKey(tc.seed + 2))
        pool_x = system.sample_states(kx, label_pool)
        pool_i = jax.random.randint(ki, (label_pool,), 0, len(grid.taus))
        lifted = jax.vmap(lift)(pool_x)
        pool_v = jnp.zeros(label_pool)
        for j in range(len(grid.taus)):
            pool_v = jnp.where(pool_i == j, grid.interpolate_values(values[j], lifted), pool_v)
        values = (pool_x, taus[pool_i], pool_v)  # what the step takes instead of the grid

    def oracle(params, k, tau_max, values):
        key = jax.random.fold_in(jax.random.PRNGKey(tc.seed + 1), k)
        kx, kt = jax.random.split(key)
        if label_pool:
            xs, ts, target = (a[jax.random.randint(kx, (label_batch,), 0, label_pool)] for a in values)
            ok = (ts <= tau_max + 1e-6).astype(target.dtype)
            v = model.batch_value(params, xs, ts)
            return jnp.sum(ok * jnp.abs(v - target)) / jnp.maximum(jnp.sum(ok), 1.0)
        xs = system.sample_states(kx, label_batch)
        n_ok = jnp.sum(taus <= tau_max + 1e-6)
        i = jax.random.randint(kt, (), 0, n_ok)
        target = grid.interpolate_values(values[i], jax.vmap(lift)(xs))
        v = model.batch_value(params, xs, jnp.full(label_batch, taus[i]))
        return jnp.mean(jnp.abs(v - target))

    @jax.jit
    def step(params, opt_state, k, values):
        xs, ts, tau_max = sample_batch(system, tc, k, None, partial(model.batch_value, params))

        def loss(p):
            total = 0.0
            if mode != "oracle":
                total = total + pde(p, xs, ts)
            if mode != "pde":
                total = total + oracle(p, k, tau_max, values)
            return total

        l, g = jax.value_and_grad(loss)(params)
        updates, opt_state = optimizer.update(g, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, l

    t0 = time.perf_counter()
    for k in range(tc.steps):
        params, opt_state, l = step(params, opt_state, jnp.asarray(k, jnp.int32), values)
        if progress is not None and (k + 1) % 1000 == 0:
            progress(k + 1)
    jax.block_until_ready(params)
    return system, model, params, time.perf_counter() - t0, float(l)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", required=True)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--modes", default="pde,pde+oracle,oracle")
    ap.add_argument("--steps", type=int, help="override the preset's steps (curriculum scaled alike)")
    args = ap.parse_args()
    grid = GridSolution.load(args.grid)
    print(f"# dubins6d_nowalls, preset {args.preset}, grid {args.grid}; slice cell-centred 121 x 121 x 72, tau = 3 s")
    print("| mode | seed | wall s | final loss | unsafe volume (grid) | safe IOU | unsafe IOU | false safe | false unsafe |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for seed in map(int, args.seeds.split(",")):
        for mode in args.modes.split(","):
            base = load_preset("dubins6d", args.preset)
            over = {"system": "dubins6d_nowalls", "train.seed": seed}
            if args.steps:
                over = steps_overrides(base, "vanilla", args.steps, over)
            cfg = apply_overrides(base, over)
            system, model, params, wall, loss = train_one(cfg, grid, mode)
            slc = system.evaluation_slice()
            tau = float(grid.taus[-1])
            vl = map_chunks(lambda x: model.batch_value(params, x, jnp.full(x.shape[0], tau)), slc.states)
            vg = map_chunks(lambda x: lifted_value(grid, x, -1, system), slc.states)
            m = set_metrics(vl, vg)
            print(f"| {mode} | {seed} | {wall:.0f} | {loss:.4f} | {100 * m['learned_unsafe_volume']:.2f}% "
                  f"({100 * m['grid_unsafe_volume']:.2f}%) | {m['iou']:.4f} | {m['iou_unsafe']:.3f} | "
                  f"{100 * m['false_safe']:.2f}% | {100 * m['false_unsafe']:.2f}% |", flush=True)


if __name__ == "__main__":
    main()
