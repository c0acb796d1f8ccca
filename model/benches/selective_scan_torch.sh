#!/usr/bin/env bash
# Runs the PyTorch reference selective scan benchmark in its own virtual environment
# (target/torch-bench-venv), installing the torch wheel from PyPI on first use.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="$root/target/torch-bench-venv"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet torch
fi
exec "$venv/bin/python" "$root/model/benches/selective_scan_torch.py" "$@"
