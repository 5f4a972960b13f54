"""Running madr commands from a benchmark script: the installed ``madr`` beside this interpreter, echoed, and
a failure that stops the script with the command's last error lines."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MADR = str(Path(sys.executable).parent / "madr")


def sh(args: list[str]) -> subprocess.CompletedProcess:
    """Run ``args`` in the repository root, print it first; exit the script if it fails."""
    print("$", " ".join(args), flush=True)
    res = subprocess.run(args, cwd=REPO, capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"failed ({res.returncode}): {' '.join(args)}\n{res.stderr[-2000:]}")
    return res
