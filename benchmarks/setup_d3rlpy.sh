#!/usr/bin/env bash
# d3rlpy 2.8.1 pins gymnasium==1.0.0, which conflicts with gymnasium-robotics (>= 1.2), so
# it lives in its own venv. It only trains and exports TorchScript policies; they are
# evaluated in the project's .venv by the same rollout loop as STP.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv-d3rlpy/bin/python ] || python3 -m venv .venv-d3rlpy
.venv-d3rlpy/bin/pip install -q "torch==${STP_TORCH_VERSION:-2.13.0}" d3rlpy==2.8.1 h5py
