"""MPC dataset generation speed and its share of an MPC-guided training run.

    .venv/bin/python benchmarks/mpc.py [--system dubins6d] [--starts 100,1000] [--widths 128,512] [--threads 1]

For M start states, N = 100 samples, K = 10 iterations, H = 10 steps of
dt = 0.02 s (the paper's settings), prints seconds per dataset, labels per
second (with and without labels along the best trajectory) and network
evaluations per label. The share of training is for the paper preset's
schedule: (datasets x generation time) / (that + steps x step time).
"""
from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--system", default="dubins6d")
    ap.add_argument("--starts", default="100,1000")
    ap.add_argument("--widths", default="128,512")
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--horizon-steps", type=int, default=10)
    ap.add_argument("--chunk", type=int, default=100)
    ap.add_argument("--threads", type=int)
    args = ap.parse_args()
    if args.threads:
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: args.threads]))

    import jax
    import jax.numpy as jnp

    from madr.mpc import MPC, generate_dataset  # noqa: F401
    from madr.training.config import config_from_dict, load_preset
    from madr.training.supervision import dataset_schedule
    from madr.training.trainer import build_model

    N, K, H = args.samples, args.iterations, args.horizon_steps
    print(f"# mpc: system={args.system}, N={N}, K={K}, H={H}, dt=0.02, chunk={args.chunk} starts, "
          f"cores={len(os.sched_getaffinity(0))}, backend={jax.default_backend()}")
    print("| width | starts M | s / dataset | labels | labels/s | start states/s | net evals / label |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    per_width = {}
    for width in map(int, args.widths.split(",")):
        cfg = config_from_dict({"system": args.system, "model": {"width": width, "depth": 3}})
        system, model = build_model(cfg)
        params = model.init(jax.random.PRNGKey(0))
        mpc = MPC(system, model.value, perspective="control", samples=N, iterations=K, horizon_steps=H, dt=0.02)
        # Compile on one chunk first.
        generate_dataset(mpc, params, jax.random.PRNGKey(1), args.chunk, 1.0, 1.0, args.chunk)
        for M in map(int, args.starts.split(",")):
            t0 = time.perf_counter()
            d = generate_dataset(mpc, params, jax.random.PRNGKey(2), M, 1.0, 1.0, args.chunk)
            dt = time.perf_counter() - t0
            n_lab = d["values"].size
            evals = M * (K * N * (H + 1) + H)  # opponent gradients + cost-to-go values + labelled rollout
            print(f"| {width} | {M} | {dt:.2f} | {n_lab} | {n_lab / dt:,.0f} | {M / dt:,.1f} | {evals / n_lab:,.0f} |",
                  flush=True)
            per_width[width] = (dt / M)
    # Share of a paper-preset run spent generating data (per perspective; madr has two).
    from madr.training.trainer import make_optimizer, make_supervised_step
    from madr.training.supervision import MPCSupervisor

    paper = load_preset(args.system, "paper")
    n_sets = len(dataset_schedule(paper.train, paper.mpc, build_model(paper)[0].horizon))
    print(f"\npaper preset ({paper.train.steps} steps, batch {paper.train.batch_size}): {n_sets} datasets x "
          f"{paper.mpc.dataset_size} start states per perspective; madr has two perspectives")
    print("| width | MADR step s | steps h | generation h | generation share |")
    print("|---:|---:|---:|---:|---:|")
    for width, s_per_start in per_width.items():
        cfg = config_from_dict({**paper.to_dict(), "method": "madr", "model": {**paper.to_dict()["model"], "width": width}})
        _, model = build_model(cfg)
        sup = MPCSupervisor(cfg, model)
        cap = sup.capacity
        n = model.system.state_dim
        sup.data = {p: (jnp.zeros((cap, n)), jnp.zeros(cap), jnp.zeros(cap), jnp.asarray(cap, jnp.int32))
                    for p in sup.perspectives}
        opt = make_optimizer(cfg.train)
        step = make_supervised_step(cfg, model, opt, sup)
        params = model.init(jax.random.PRNGKey(0))
        state = opt.init(params)
        k = jnp.asarray(1000, jnp.int32)
        jax.block_until_ready(step(params, state, k, sup.data))
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(step(params, state, k, sup.data))
            times.append(time.perf_counter() - t0)
        st = sorted(times)[1]
        train_h = st * paper.train.steps / 3600
        gen_h = 2 * n_sets * paper.mpc.dataset_size * s_per_start / 3600
        print(f"| {width} | {st:.3f} | {train_h:.1f} | {gen_h:.1f} | {100 * gen_h / (gen_h + train_h):.0f}% |", flush=True)


if __name__ == "__main__":
    main()
