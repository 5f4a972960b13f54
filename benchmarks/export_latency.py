"""Latency of an exported safety filter's decision (`madr export`), jax.export and ONNX paths.

Trains a short dubins6d run with the 3 x 128 network (latency depends on the network and the system, not
on how well it is trained), exports it, and times ``decide(x, u_nominal, tau)`` through ``madr.deploy``:
one state at a time (the control-rate case) and batches of 1,024, median and p99 over repeated calls.
The ONNX runtime gets one thread for single states (a thread pool only adds wake-up latency there) and
its default for batches. Writes ``benchmarks/results/export_latency.json`` and prints the table.

    .venv/bin/python benchmarks/export_latency.py [--system dubins6d] [--repeats 2000] [--out DIR]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

RESULTS = Path(__file__).parent / "results" / "export_latency.json"


def _times(call, repeats: int) -> list[float]:
    for _ in range(min(50, repeats)):
        call()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        call()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", default="dubins6d")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=2000, help="single-state calls timed per path")
    ap.add_argument("--batch-repeats", type=int, default=50)
    ap.add_argument("--out", help="working directory (default: a temporary one)")
    args = ap.parse_args()

    from madr.cli import main as madr
    from madr.deploy import load

    work = Path(args.out or tempfile.mkdtemp(prefix="madr-export-latency-"))
    work.mkdir(parents=True, exist_ok=True)
    cfg = work / "net.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"width": args.width, "depth": args.depth},
                                   "train": {"steps": 20, "batch_size": 256, "curriculum_steps": 10,
                                             "checkpoint_every": 20, "log_every": 10}}))
    run, exp = work / "run", work / "export"
    if not run.exists():
        assert madr(["train", args.system, "--config", str(cfg), "--out", str(run), "--no-progress", "--quiet"]) == 0
    if not exp.exists():
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # the manifest's JSON
            assert madr(["export", str(run), "--out", str(exp), "--json"]) == 0
        print(f"export: {time.perf_counter() - t:.1f} s")
    man = json.loads((exp / "manifest.json").read_text())
    n, m = man["state"]["dim"], man["control"]["dim"]
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(man["state"]["sampling_box"]["lo"]), np.asarray(man["state"]["sampling_box"]["hi"])
    xs = rng.uniform(lo, hi, (1024, n)).astype(np.float32)
    us = rng.uniform(-1, 1, (1024, m)).astype(np.float32)
    tau = float(man["horizon"])
    rows = []
    for runtime in ("jax", "onnx"):
        single = load(exp, runtime=runtime, threads=1 if runtime == "onnx" else None)
        batch = load(exp, runtime=runtime)
        i = iter(range(10**9))
        t1 = _times(lambda: single.decide(xs[next(i) % 1024], us[0], tau), args.repeats)
        tb = _times(lambda: batch.decide(xs, us, tau), args.batch_repeats)
        for kind, ts, size in (("single", t1, 1), ("batch", tb, 1024)):
            ms = 1e3 * np.asarray(ts)
            rows.append({"runtime": runtime, "call": kind, "batch": size, "calls": len(ts),
                         "median_ms": round(float(np.median(ms)), 4), "p99_ms": round(float(np.percentile(ms, 99)), 4),
                         "per_state_us": round(1e3 * float(np.median(ms)) / size, 2)})
    record = {"system": args.system, "network": f"{args.depth} x {args.width}", "parameters": man["network"]["parameters"],
              "function": "decide(x, u_nominal, tau): least-restrictive filter", "rows": rows,
              "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.processor() or 'cpu'}",
              "date": time.strftime("%Y-%m-%d"),
              "command": "benchmarks/export_latency.py " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in
                                                                     vars(args).items() if v is not None and k != "out")}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(record, indent=2) + "\n")
    print(f"{args.system}, network {record['network']} ({record['parameters']} parameters), {record['machine']}")
    print("| runtime | call | median ms | p99 ms | us per state |")
    print("|---|---|---:|---:|---:|")
    for r in rows:
        print(f"| {r['runtime']} | {r['call']} ({r['batch']}) | {r['median_ms']:.3f} | {r['p99_ms']:.3f} | "
              f"{r['per_state_us']:.1f} |")


if __name__ == "__main__":
    main()
