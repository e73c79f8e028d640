#!/usr/bin/env bash
# Creates .venv (if missing) and installs nurbs-env into it, editable, with the extra `dev`: every
# optional feature (`all`) plus the test suite's oracles and the documentation tools.
# torch is pinned first to the CPU build this kind of machine keeps on disk, so that no
# dependency pulls a multi-GB CUDA build; pass TORCH_SPEC to choose another one.
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install -q "${TORCH_SPEC:-torch==2.13.0}"
.venv/bin/python -m pip install -q -e ".[dev]"
# compile the CPU kernels now (once per install), not inside the first timed run
.venv/bin/python -m nurbs_env.precompile
