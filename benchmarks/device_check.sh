#!/usr/bin/env bash
# One-shot accelerator check (benchmarks/device_check.py): training-step time at the paper's size,
# MPC labels/s at the paper's MPC settings, XLA memory, a few minutes of paper-preset training;
# prints one markdown table for benchmarks/README.md. Under 10 minutes on one GPU.
#
#   benchmarks/device_check.sh               # GPU (needs a GPU JAX: pip install 'jax[cuda12]==0.10.2')
#   benchmarks/device_check.sh --cpu-smoke   # small sizes, any CPU: the same table
#
# Python: $PYTHON, else .venv/bin/python, else python3. Extra arguments go to the script
# (--devices N, --train-minutes M, --json FILE, --skip-train).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY="$(command -v python3)"
if command -v nvidia-smi >/dev/null 2>&1; then
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >&2 || true
fi
exec "$PY" benchmarks/device_check.py "$@"
