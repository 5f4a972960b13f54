"""Seconds a preset's MPC label datasets take, one by one, as a training makes them.

    .venv/bin/python benchmarks/label_schedule.py SYSTEM PRESET [--method madr] [--datasets 0,4,-1] [--seed 0] [--chunk N]
    .venv/bin/python benchmarks/label_schedule.py SYSTEM PRESET --datasets 9 --against-full-scan --repeats 3

For each chosen dataset of the preset's schedule (``dataset_schedule``: the training step and the
curriculum time-to-go ``tau_c``), times ``MPCSupervisor.generate`` (both perspectives for ``madr``, the
run's start states, chunks and search) on the preset's untrained network: a label's cost does not depend
on the weights. The first dataset is made once untimed first, so no row includes compiling. Printed per
dataset: the step, ``tau_c``, the rollout steps a start can have left (``min(H, round(tau_c / dt))``, the
most a rollout computes since rollouts stop at the end of the game), that as a share of ``H``, and the
seconds; then the total over the chosen datasets. Machine: whatever runs it; say which when quoting it.

``--against-full-scan`` also times, in the same process and interleaved (``--repeats`` rounds), a second
supervisor whose rollouts were compiled with the full H-step ``lax.scan`` that ``held_scan`` replaced (every
step computed, the finished ones held): the old cost on the same data, free of the machine's drift between
processes, and the largest difference between the two datasets' labels.
"""
from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("system")
    ap.add_argument("preset")
    ap.add_argument("--method", default="madr")
    ap.add_argument("--datasets", default="all", help="indices into the schedule, comma-separated, or all")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, help="start states per compiled call (default: the preset's mpc.chunk)")
    ap.add_argument("--against-full-scan", action="store_true", help="also time the full H-step scan, interleaved")
    ap.add_argument("--repeats", type=int, default=1, help="rounds of every chosen dataset")
    args = ap.parse_args()

    import jax

    from madr.training.config import config_from_dict, load_preset
    from madr.training.supervision import MPCSupervisor
    from madr.training.trainer import build_model

    cfg = load_preset(args.system, args.preset)
    d = cfg.to_dict()
    mpc = {**d["mpc"], **({"chunk": args.chunk} if args.chunk else {})}
    cfg = config_from_dict({**d, "method": args.method, "train": {**d["train"], "seed": args.seed}, "mpc": mpc})
    _, model = build_model(cfg)
    sup = MPCSupervisor(cfg, model)
    if not sup.active:
        raise SystemExit(f"method {args.method} makes no MPC labels")
    params = model.init(jax.random.PRNGKey(args.seed))
    schedule = sorted(sup.schedule.items())
    picks = range(len(schedule)) if args.datasets == "all" else [int(i) for i in args.datasets.split(",")]
    if any(not -len(schedule) <= i < len(schedule) for i in picks):
        raise SystemExit(f"--datasets: indices from {-len(schedule)} to {len(schedule) - 1} "
                         f"({args.system}/{args.preset} makes {len(schedule)} datasets)")
    m = cfg.mpc
    print(f"# {args.system}/{args.preset}, method {args.method}: {len(schedule)} datasets of {m.dataset_size} starts "
          f"per perspective ({', '.join(sup.perspectives)}), search {m.samples} x {m.iterations}, H = "
          f"{m.horizon_steps} x {m.dt} s, chunk {m.chunk}, warm start {m.warm_start}; "
          f"cores {len(os.sched_getaffinity(0))}, backend {jax.default_backend()}")
    sups = {"held": sup}
    sup.generate(params, *schedule[0])  # compile
    if args.against_full_scan:
        import madr.mpc as mpc_module

        original = mpc_module.held_scan
        mpc_module.held_scan = lambda body, carry, length, *_: jax.lax.scan(body, carry, jax.numpy.arange(length))
        try:  # compiled (traced) while the full scan stands in; the compiled program keeps it
            sups["full scan"] = MPCSupervisor(cfg, model)
            sups["full scan"].generate(params, *schedule[0])
        finally:
            mpc_module.held_scan = original
    print("| dataset | step | tau_c s | steps left at most | share of H | loop | s |")
    print("|---:|---:|---:|---:|---:|---|---:|")
    total = {k: 0.0 for k in sups}
    for _ in range(args.repeats):
        for i in picks:
            step, tau_c = schedule[i]
            left = min(m.horizon_steps, round(tau_c / m.dt))
            data = {}
            for name, s_ in sups.items():
                t0 = time.perf_counter()
                s_.generate(params, step, tau_c)
                s = time.perf_counter() - t0
                total[name] += s
                data[name] = s_.data
                print(f"| {i % len(schedule)} | {step} | {tau_c:.3f} | {left} | {left / m.horizon_steps:.3f} | {name} | "
                      f"{s:.1f} |", flush=True)
            if len(data) > 1:
                diff = max(float(abs(a[2] - b[2]).max()) for a, b in zip(data["held"].values(), data["full scan"].values()))
                print(f"| | | | | | labels, largest difference | {diff:.3g} |", flush=True)
    for name, t in total.items():
        print(f"\n{name}: total over {len(picks)} datasets x {args.repeats}: {t:.1f} s", end="")
    print()


if __name__ == "__main__":
    main()
