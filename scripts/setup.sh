#!/usr/bin/env bash
# Sets up torchrl_delay in a virtual environment (default .venv), from nothing.
#
# torch comes first and pinned: asking pip for an open torch range with no torch installed
# can pull a multi-GB CUDA build; 2.13.0 is the CPU build this project is tested with.
# Every other dependency, those of the recipes, test, bench and docs extras included, comes
# from requirements.lock (exact versions, hash-checked: the ones the committed results were
# measured on; scripts/lock.sh says how to upgrade them), then the package itself without
# resolving anything more. To install the library into an environment of one's own instead,
# see the README (pip install, with torch first).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet "torch==2.13.0"
"$VENV/bin/python" -m pip install --quiet --require-hashes -r requirements.lock
"$VENV/bin/python" -m pip install --quiet --no-deps -e .
"$VENV/bin/python" -c "import torch, torchrl, tensordict, gymnasium, mujoco, torchrl_delay; \
print('torchrl_delay', torchrl_delay.__version__, '| torch', torch.__version__, \
'| torchrl', torchrl.__version__, '| mujoco', mujoco.__version__)"
