"""One-shot accelerator check: training step, MPC labels/s, XLA memory, a few minutes of paper training.

    benchmarks/device_check.sh               # on the GPU machine, < 10 minutes
    benchmarks/device_check.sh --cpu-smoke   # the same checks at small sizes (CPU, about a minute)

Prints one markdown table (keep it in benchmarks/README.md). Rows:

* training step: the real compiled vanilla step (``make_train_step``) on
  ``dubins6d`` at the paper's size (3 x 512 sine network, 65,536 points),
  compile time separate, median of ``--repeats`` calls after a warm-up;
* XLA memory of that step (arguments + outputs + temporaries, XLA's plan);
* MPC labels/s at the paper's MPC settings (``src/madr/presets/dubins6d/paper.yaml``:
  N 100, K 10, H 10 x 0.02 s, control perspective, trajectory labels) on an
  untrained 3 x 512 network, for the preset's chunk and a larger one: median
  of 3 ``generate_dataset`` calls (as training uses it) after one of the same
  shapes that compiles;
* the device's peak memory (``memory_stats``; not reported by XLA:CPU);
* paper-preset training: ``madr.training.train`` on the dubins6d paper preset
  (vanilla) for as many steps as fit ``--train-minutes`` at the measured step
  time, curriculum scaled as ``madr train --steps`` does, with the full
  150,000-step estimate.

All checks use every visible device (``train.devices: all``) unless
``--devices N``. ``--json FILE`` also writes the numbers.
"""
from __future__ import annotations

import argparse
import json
import platform
import shutil
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Sizes: (paper/GPU, --cpu-smoke)
SIZES = {
    False: dict(width=512, batch=65_536, starts=1_000, chunks=(100, 1_000), mpc={}, train_width=None,
                train_batch=None),
    True: dict(width=64, batch=2_048, starts=40, chunks=(10, 20), mpc={"samples": 20, "iterations": 3},
               train_width=64, train_batch=1_024),
}


def device_line(jax) -> str:
    d = jax.devices()
    kind = getattr(d[0], "device_kind", d[0].platform)
    cpu = f", cpu={platform.processor() or platform.machine()}" if d[0].platform == "cpu" else ""
    prec = jax.config.jax_default_matmul_precision or "default"
    return (f"{len(d)} x {kind} ({d[0].platform}), {jax.process_count()} process(es), jax {jax.__version__}, "
            f"matmul precision {prec}{cpu}")


def peak_memory_mb(jax) -> float | None:
    stats = [dev.memory_stats() for dev in jax.local_devices()]
    peaks = [s.get("peak_bytes_in_use") for s in stats if s]
    return max(peaks) / 2**20 if peaks and all(p is not None for p in peaks) else None


def xla_mb(compiled) -> float:
    mem = compiled.memory_analysis()
    if mem is None:
        return float("nan")
    return (mem.argument_size_in_bytes + mem.output_size_in_bytes + mem.temp_size_in_bytes) / 2**20


def check_step(width: int, batch: int, devices, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp

    from madr import parallel as par
    from madr.training.config import config_from_dict
    from madr.training.trainer import build_model, make_optimizer, make_train_step, training_mesh

    cfg = config_from_dict({"system": "dubins6d", "model": {"width": width, "depth": 3},
                            "train": {"batch_size": batch, "steps": 1000, "curriculum_steps": 1000,
                                      "devices": devices}})
    _, model = build_model(cfg)
    mesh = training_mesh(cfg)
    opt = make_optimizer(cfg.train)
    step = make_train_step(cfg, model, opt, mesh)
    params = model.init(jax.random.PRNGKey(0))
    state = opt.init(params)
    params, state = par.put((params, state), mesh)
    k = jnp.asarray(500, jnp.int32)
    t0 = time.perf_counter()
    compiled = step.lower(params, state, k).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(params, state, k))  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(params, state, k))
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {"width": width, "batch": batch, "devices": par.size(mesh), "compile_s": compile_s, "step_s": med,
            "points_per_s": batch / med, "xla_mb": xla_mb(compiled)}


def check_mpc(width: int, starts: int, chunk: int, devices, overrides: dict) -> dict:
    """Labels/s of ``generate_dataset`` (control perspective) at the paper preset's MPC settings."""
    import jax
    import jax.numpy as jnp

    from madr import parallel as par
    from madr.mpc import MPC, generate_dataset
    from madr.training.config import apply_overrides, load_preset
    from madr.training.trainer import build_model

    cfg = load_preset("dubins6d", "paper")
    cfg = apply_overrides(cfg, {"model.width": width, "train.devices": devices,
                                **{f"mpc.{k}": v for k, v in overrides.items()}})
    m = cfg.mpc
    system, model = build_model(cfg)
    mesh = par.make_mesh(devices)
    mpc = MPC(system, model.value, perspective="control", samples=m.samples, iterations=m.iterations,
              horizon_steps=m.horizon_steps, dt=m.dt, integrator=m.integrator, mode=m.mode,
              std_decay=m.std_decay, trajectory_labels=m.trajectory_labels)
    params = par.put(model.init(jax.random.PRNGKey(0)), mesh)
    key = jax.random.PRNGKey(1)
    tau = system.horizon
    t0 = time.perf_counter()
    generate_dataset(mpc, params, key, starts, tau, tau, chunk, mesh=mesh)  # compile + same shapes
    warm_s = time.perf_counter() - t0
    walls = []
    for i in range(3):
        t0 = time.perf_counter()
        d = generate_dataset(mpc, params, jax.random.fold_in(key, i + 1), starts, tau, tau, chunk, mesh=mesh)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    mem = float("nan")
    try:  # XLA's plan for one chunk
        fn = mpc.compiled_labels if mesh is None else mpc.sharded_labels(mesh)
        rows = chunk if mesh is None else -(-chunk // mesh.size) * mesh.size
        x0 = jnp.zeros((rows, system.state_dim))
        mem = xla_mb(fn.lower(params, key, x0, jnp.zeros(rows), jnp.asarray(tau, x0.dtype), jnp.arange(rows)).compile())
    except Exception:  # noqa: BLE001 (memory plan is informative only)
        pass
    n = int(d["values"].size)
    return {"width": width, "samples": m.samples, "iterations": m.iterations, "horizon_steps": m.horizon_steps,
            "dt": m.dt, "starts": starts, "chunk": chunk, "devices": par.size(mesh), "labels": n, "wall_s": wall,
            "labels_per_s": n / wall, "starts_per_s": starts / wall, "first_call_s": warm_s, "xla_mb": mem}


def check_training(minutes: float, step_s: float, devices, width, batch, out: Path) -> dict:
    import jax

    from madr.training.config import apply_overrides, load_preset
    from madr.training import train

    cfg = load_preset("dubins6d", "paper")
    steps = max(10, int(minutes * 60 / step_s))
    frac = min(1.0, cfg.train.curriculum_steps / cfg.train.steps)
    over = {"train.steps": steps, "train.curriculum_steps": max(1, round(frac * steps)), "train.devices": devices,
            "train.checkpoint_every": steps, "train.log_every": max(1, steps // 20)}
    if width:
        over["model.width"] = width
    if batch:
        over["train.batch_size"] = batch
    cfg = apply_overrides(cfg, over)
    if out.exists():
        shutil.rmtree(out)
    r = train(cfg, out, progress=False)
    per_step = r.wall_s / steps
    return {"steps": steps, "wall_s": r.wall_s, "s_per_step": per_step, "final_loss": r.final_loss,
            "paper_150k_h": per_step * 150_000 / 3600,
            "width": cfg.model.width, "batch": cfg.train.batch_size, "run_dir": str(out),
            "devices": len(jax.devices()) if devices == "all" else devices}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cpu-smoke", action="store_true", help="small sizes: prove the check end to end on a CPU")
    ap.add_argument("--devices", default="all", help="'all' or a device count (train.devices)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--train-minutes", type=float, default=None, help="paper-preset training budget (default 3; "
                    "cpu-smoke 0.3)")
    ap.add_argument("--skip-train", action="store_true", help="step and MPC rows only")
    ap.add_argument("--width", type=int, help="network width for the step and MPC rows (default 512; smoke 64)")
    ap.add_argument("--batch", type=int, help="training-step points (default 65,536; smoke 2,048)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "device_check"), help="folder for the training run")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    devices = args.devices if args.devices == "all" else int(args.devices)
    smoke = args.cpu_smoke
    size = dict(SIZES[smoke])
    size["width"] = args.width or size["width"]
    size["batch"] = args.batch or size["batch"]
    minutes = args.train_minutes if args.train_minutes is not None else (0.3 if smoke else 3.0)

    import jax

    if not smoke and jax.default_backend() == "cpu":
        print("device_check: no accelerator visible to JAX (backend cpu); install a GPU JAX "
              "(pip install 'jax[cuda12]==0.10.2') or run with --cpu-smoke", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    res = {"device": device_line(jax), "mode": "cpu-smoke" if smoke else "full"}
    res["step"] = check_step(size["width"], size["batch"], devices, args.repeats)
    res["mpc"] = [check_mpc(size["width"], size["starts"], c, devices, size["mpc"]) for c in size["chunks"]]
    if not args.skip_train:
        res["train"] = check_training(minutes, res["step"]["step_s"], devices, size["train_width"],
                                      size["train_batch"], Path(args.out) / "paper_vanilla")
    res["peak_mb"] = peak_memory_mb(jax)
    res["total_s"] = time.perf_counter() - t_start
    print(table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


def table(r: dict) -> str:
    s, rows = r["step"], []
    rows.append(("device", r["mode"], r["device"]))
    rows.append(("training step", f"vanilla, 3 x {s['width']}, {s['batch']:,} points, {s['devices']} device(s)",
                 f"{s['step_s']:.4f} s median ({s['points_per_s']:,.0f} points/s; compile {s['compile_s']:.1f} s)"))
    rows.append(("XLA memory, training step", "arguments + outputs + temporaries, per device", f"{s['xla_mb']:,.0f} MB"))
    for m in r["mpc"]:
        rows.append((f"MPC labels, chunk {m['chunk']}",
                     f"control, N {m['samples']}, K {m['iterations']}, H {m['horizon_steps']} x {m['dt']:g} s, "
                     f"3 x {m['width']}, {m['starts']:,} starts",
                     f"{m['labels_per_s']:,.0f} labels/s ({m['starts_per_s']:,.1f} starts/s, {m['labels']:,} labels "
                     f"in {m['wall_s']:.1f} s; XLA memory {m['xla_mb']:,.1f} MB per chunk and device)"))
    peak = r.get("peak_mb")
    rows.append(("device peak memory", "memory_stats()", f"{peak:,.0f} MB" if peak is not None else "n/a (not reported)"))
    if "train" in r:
        t = r["train"]
        rows.append(("paper-preset training", f"dubins6d vanilla, 3 x {t['width']}, {t['batch']:,} points, "
                     f"{t['steps']:,} steps",
                     f"{t['wall_s']:.1f} s, {t['s_per_step']:.4f} s/step, final loss {t['final_loss']:.4e}; "
                     f"150,000 steps ~ {t['paper_150k_h']:.2f} h"))
    rows.append(("total", "", f"{r['total_s']:.0f} s"))
    out = ["| check | setting | result |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
