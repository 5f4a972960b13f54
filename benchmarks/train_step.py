"""Compiled training-step time and memory for the vanilla DeepReach loss.

    .venv/bin/python benchmarks/train_step.py [--threads 1] [--system dubins6d] [--repeats 5]

Prints a markdown table: compile time (first call, separate), median step time
over ``--repeats`` calls after one warm-up call, points per second, and XLA's
memory plan for the step (arguments + outputs + temporaries). The step is the
real one (`madr.training.trainer.make_train_step`): sampling, value and
gradients, HJI-VI residual, Adam update. Fixed seed.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=None, help="pin to this many cores (default: all)")
    ap.add_argument("--system", default="dubins6d")
    ap.add_argument("--widths", default="128,256,512")
    ap.add_argument("--batches", default="8192,65536")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sine", default="auto", choices=("auto", "poly", "builtin"))
    args = ap.parse_args()
    if args.threads:
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: args.threads]))

    import jax
    import jax.numpy as jnp

    from madr.training.config import config_from_dict
    from madr.training.trainer import build_model, make_optimizer, make_train_step

    cores = len(os.sched_getaffinity(0))
    print(f"# train_step: system={args.system}, sine={args.sine}, backend={jax.default_backend()}, "
          f"cores={cores}, cpu={platform.processor() or platform.machine()}, jax={jax.__version__}")
    print("| width | batch | compile s | step s (median) | points/s | XLA memory MB |")
    print("|---:|---:|---:|---:|---:|---:|")
    for width in map(int, args.widths.split(",")):
        for batch in map(int, args.batches.split(",")):
            cfg = config_from_dict({"system": args.system, "model": {"width": width, "depth": 3, "sine": args.sine},
                                    "train": {"batch_size": batch, "steps": 1000, "curriculum_steps": 1000}})
            _, model = build_model(cfg)
            opt = make_optimizer(cfg.train)
            step = make_train_step(cfg, model, opt)
            params = model.init(jax.random.PRNGKey(0))
            state = opt.init(params)
            k = jnp.asarray(500, jnp.int32)
            t0 = time.perf_counter()
            compiled = step.lower(params, state, k).compile()
            compile_s = time.perf_counter() - t0
            mem = compiled.memory_analysis()
            mem_mb = (mem.argument_size_in_bytes + mem.output_size_in_bytes + mem.temp_size_in_bytes) / 2**20 if mem else float("nan")
            jax.block_until_ready(compiled(params, state, k))  # warm-up
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(params, state, k))
                times.append(time.perf_counter() - t0)
            med = statistics.median(times)
            print(f"| {width} | {batch} | {compile_s:.1f} | {med:.4f} | {batch / med:,.0f} | {mem_mb:,.0f} |")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
