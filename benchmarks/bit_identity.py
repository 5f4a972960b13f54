"""Published numbers unchanged by a refactor: tiny vanilla, madr and ISAACS runs trained by two commits.

A detached worktree of ``--before`` (under a temporary directory) and this checkout each train the same three
tiny runs, with this interpreter and ``PYTHONPATH`` pointing at the tree's ``src`` (so both use the same
installed JAX). Every checkpoint's arrays (parameters, optimiser state, MPC datasets, ISAACS buffers and
leaderboards) must be equal to the bit, and ``metrics.jsonl`` equal once wall-clock fields are dropped.

    .venv/bin/python benchmarks/bit_identity.py --before b2f4122
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
MODEL = {"width": 16, "depth": 2, "omega0": 10.0}
TRAIN = {"steps": 30, "batch_size": 64, "curriculum_steps": 20, "checkpoint_every": 15, "log_every": 5}
RUNS = {
    "vanilla": ("dubins6d", {"method": "vanilla", "model": MODEL, "train": TRAIN}),
    "madr": ("dubins6d", {"method": "madr", "model": MODEL, "train": TRAIN,
                          "mpc": {"samples": 8, "iterations": 2, "horizon_steps": 4, "dataset_size": 16,
                                  "start_step": 10, "chunk": 16, "batch_size": 16}}),
    "isaacs": ("dubins6d", {"method": "isaacs",
                            "isaacs": {"rounds": 40, "envs": 8, "env_steps": 2, "updates": 2, "warmup_rounds": 2,
                                       "eval_every": 10, "buffer_size": 1000, "critic_width": 16, "actor_width": 16,
                                       "eval_states": 16, "checkpoint_every": 20, "log_every": 10}}),
}


def train(src: Path, system: str, cfg: dict, out: Path) -> None:
    cfg_file = out.with_suffix(".yaml")
    cfg_file.write_text(yaml.safe_dump(cfg))
    env = {**os.environ, "PYTHONPATH": str(src), "JAX_PLATFORMS": "cpu"}
    cmd = [sys.executable, "-c", "import sys; from madr.cli import main; sys.exit(main())", "train", system,
           "--config", str(cfg_file), "--out", str(out), "--no-progress"]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"training failed under {src}:\n{res.stderr[-2000:]}")


def differences(a: Path, b: Path) -> list[str]:
    """What differs between two run directories' checkpoint arrays and wall-time-free metrics."""
    out = []
    ca, cb = sorted(a.glob("checkpoint_*.npz")), sorted(b.glob("checkpoint_*.npz"))
    if [p.name for p in ca] != [p.name for p in cb]:
        return [f"checkpoints {[p.name for p in ca]} vs {[p.name for p in cb]}"]
    for pa, pb in zip(ca, cb):
        za, zb = np.load(pa), np.load(pb)
        if sorted(za.files) != sorted(zb.files):
            out.append(f"{pa.name}: keys differ")
            continue
        out += [f"{pa.name}: {k}" for k in za.files if za[k].dtype.kind in "fiub" and not np.array_equal(za[k], zb[k])]
    wall = lambda r: {k: v for k, v in r.items() if "wall" not in k and not k.endswith("_s")}
    metrics = lambda d: [wall(json.loads(line)) for line in (d / "metrics.jsonl").read_text().splitlines()]
    if metrics(a) != metrics(b):
        out.append("metrics.jsonl")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="the commit to compare this checkout with")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        before = tmp / "before"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(before), args.before],
                       check=True)
        try:
            print(f"| run | checkpoints | differences ({args.before} vs this checkout) |")
            print("|---|---:|---|")
            failed = False
            for name, (system, cfg) in RUNS.items():
                dirs = []
                for label, src in (("before", before / "src"), ("after", REPO / "src")):
                    d = tmp / f"{name}-{label}"
                    train(src, system, cfg, d)
                    dirs.append(d)
                diff = differences(*dirs)
                failed |= bool(diff)
                n = len(list(dirs[0].glob("checkpoint_*.npz")))
                print(f"| {name} | {n} | {'none (bit-identical)' if not diff else ', '.join(diff)} |", flush=True)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(before)], check=False)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
