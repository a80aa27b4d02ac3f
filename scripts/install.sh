#!/usr/bin/env bash
# Creates .venv and installs stp into it. Keeps a torch that is already importable
# (for example your CUDA build); otherwise installs torch's CPU build 2.13.0 first, so
# the range in pyproject.toml does not pull a multi-GB CUDA build. MuJoCo, NumPy and the
# Gymnasium stack come at the versions in constraints.txt, those of the records.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  .venv/bin/pip install -q "torch==${STP_TORCH_VERSION:-2.13.0}"
fi
.venv/bin/pip install -q -c constraints.txt -e ".[dev]"
