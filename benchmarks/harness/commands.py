"""Running madr commands from a benchmark script: the installed ``madr`` beside this interpreter, echoed, and
a failure that stops the script with the command's last error lines; where a record was made."""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[2]
MADR = str(Path(sys.executable).parent / "madr")


def machine(cpuinfo: str = "/proc/cpuinfo") -> str:
    """This machine in words: architecture, CPU model with its family, model number and AVX-512 where
    /proc/cpuinfo has them, cores (XLA:CPU compiles for the host CPU, so a float32 result is reproduced to the bit
    only on the same kind of CPU: one model name covers several generations)."""
    model = platform.processor() or "cpu"
    try:
        with open(cpuinfo) as f:
            info = f.read().split("\n\n")[0]  # the first processor's entry
    except OSError:
        info = ""
    field = lambda key: next((ln.split(":", 1)[1].strip() for ln in info.splitlines()
                              if ln.split(":", 1)[0].strip() == key), None)
    model = field("model name") or model
    kind = [f"family {field('cpu family')}, model {field('model')}"] if field("cpu family") else []
    if " avx512f" in f" {field('flags') or ''} ":
        kind.append("AVX-512")  # two chips of one name may compile differently (2026-12-24: seeds did not repeat)
    detail = f" ({', '.join(kind)})" if kind else ""
    return f"{platform.machine()}, {model}{detail}, {os.cpu_count()} cores"


def provenance() -> dict:
    """What made a record: ``machine()``, the JAX version and the commit, ``-dirty`` where the working tree had
    uncommitted changes (such a record cannot be regenerated from any commit)."""
    from importlib.metadata import version

    def git(*a) -> str:
        try:
            return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True).stdout.strip()
        except OSError:  # no git: the commit is unknown
            return ""

    commit = git("rev-parse", "--short=12", "HEAD") or "unknown"
    code = ("src", "pyproject.toml", "benchmarks/*.py", "benchmarks/variants")  # not the results files it writes
    dirty = bool(git("status", "--porcelain", "--untracked-files=no", "--", *code))
    return {"machine": machine(), "jax": version("jax"), "commit": commit + ("-dirty" if dirty else "")}


def sh(args: list[str], ok: tuple[int, ...] = (0,)) -> subprocess.CompletedProcess:
    """Run ``args`` in the repository root, print it first; exit the script if its exit status is not in ``ok``
    (``madr verify``: ``(0, 1)``, 1 being "not certified", still a result)."""
    print("$", " ".join(args), flush=True)
    res = subprocess.run(args, cwd=REPO, capture_output=True, text=True)
    if res.returncode not in ok:
        sys.exit(f"failed ({res.returncode}): {' '.join(args)}\n{res.stderr[-2000:]}")
    return res


def subcommands(description: str, commands: dict[str, tuple[Callable, Callable | None]]) -> None:
    """A script's command line: ``name -> (function, add_arguments or None)``; parse ``sys.argv`` and call the
    chosen function with the parsed arguments."""
    ap = argparse.ArgumentParser(description=description)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name, (func, add_arguments) in commands.items():
        p = sub.add_parser(name)
        if add_arguments is not None:
            add_arguments(p)
        p.set_defaults(func=func)
    args = ap.parse_args()
    args.func(args)
