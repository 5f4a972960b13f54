"""Ctrl-C and SIGTERM at random times across train, verify, evaluate filter and matchup: how each ends.

    .venv/bin/python benchmarks/signal_stress.py [--signals 20] [--seed 0] [--work /tmp/madr_signal_stress]

Each case starts the installed ``madr`` console script, waits a random 1.5-8 s (import, compile or the work
itself), sends SIGINT (every third case SIGTERM) and records the exit code, whether stderr ended in one
``madr: error:`` line, whether a traceback was printed, and whether a ``.*.tmp`` file was left. A segfault is
exit code -11 (or 139). Writes ``benchmarks/trust/signal_stress.md`` and prints the same table.
"""
from __future__ import annotations

import argparse
import os
import platform
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
MADR = Path(sys.executable).parent / "madr"
TINY = {"model": {"width": 16, "depth": 2}, "train": {"steps": 20, "batch_size": 256, "curriculum_steps": 10,
                                                      "checkpoint_every": 5, "log_every": 5}}


def run(args, cwd, **kw):
    return subprocess.run([str(MADR), *args], cwd=cwd, capture_output=True, text=True, **kw)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--signals", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", default="/tmp/madr_signal_stress")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    (work / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    if not (work / "dubins" / "summary.json").exists():  # a learned Dubins value for verify and filter
        res = run(["train", "dubins6d", "--config", "tiny.yaml", "--out", "dubins", "--no-progress"], work, env=env)
        assert res.returncode == 0, res.stderr
    commands = {
        "train": ["train", "dubins6d", "--config", "tiny.yaml", "--steps", "2000", "--out", "sig_train",
                  "--no-progress"],
        "verify": ["verify", "dubins", "--n", "200000", "--epsilon", "0.001", "--beta", "1e-6", "--out", "sig_verify",
                   "--no-progress"],
        "filter": ["evaluate", "filter", "dubins", "--n", "200", "--adversary", "value,mpc", "--out", "sig_filter",
                   "--no-progress"],
        "matchup": ["matchup", "drone20d", "--evaders", "zero,random", "--pursuers", "zero,random", "--n", "3000",
                    "--out", "sig_matchup", "--no-progress"],
    }
    rng = random.Random(args.seed)
    rows = []
    for i in range(args.signals):
        name = list(commands)[i % len(commands)]
        sig = signal.SIGTERM if i % 3 == 2 else signal.SIGINT
        delay = rng.uniform(1.5, 8.0)
        p = subprocess.Popen([str(MADR), *commands[name]], cwd=work, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        p.send_signal(sig)
        _, err = p.communicate(timeout=300)
        last = (err.strip().splitlines() or [""])[-1]
        tmp = sorted(str(q.relative_to(work)) for q in work.rglob(".*.tmp"))
        rows.append({"case": i + 1, "command": name, "signal": sig.name, "after_s": round(delay, 2),
                     "exit": p.returncode, "segfault": p.returncode in (-11, 139),
                     "one_line": last.startswith("madr: error:") or p.returncode == 0,
                     "traceback": "Traceback" in err, "tmp_left": len(tmp)})
        for q in tmp:
            (work / q).unlink()
        print(rows[-1], flush=True)
    seg = sum(r["segfault"] for r in rows)
    lines = [f"# Signals at random times ({len(rows)} cases, seed {args.seed})", "",
             f"Command: `.venv/bin/python benchmarks/signal_stress.py --signals {args.signals} --seed {args.seed}`; "
             f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
             f"{time.strftime('%Y-%m-%d')}.", "",
             f"Segfaults: **{seg}**; tracebacks: {sum(r['traceback'] for r in rows)}; cases not ending in one "
             f"`madr: error:` line: {sum(not r['one_line'] for r in rows)}; temporary files left: "
             f"{sum(r['tmp_left'] for r in rows)}.", "",
             "| case | command | signal | after s | exit code | one line | traceback | .tmp left |",
             "|---:|---|---|---:|---:|---|---|---:|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['command']} | {r['signal']} | {r['after_s']} | {r['exit']} | "
                     f"{'yes' if r['one_line'] else 'NO'} | {'YES' if r['traceback'] else 'no'} | {r['tmp_left']} |")
    out = REPO / "benchmarks" / "trust" / "signal_stress.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if seg == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
