"""Running madr commands from a benchmark script: the installed ``madr`` beside this interpreter, echoed, and
a failure that stops the script with the command's last error lines."""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[2]
MADR = str(Path(sys.executable).parent / "madr")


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
