#!/usr/bin/env bash
# Writes requirements.lock: every dependency of torchrl_delay and of the extras the README's
# commands need (recipes, test, bench and docs) at one exact version, with its hashes, which
# scripts/setup.sh installs. The committed results were measured on these versions (each
# result file records the versions it ran on, and BENCHMARKS.md marks those that differ from
# the lock).
#
#   bash scripts/lock.sh            # re-resolve, keeping the pinned versions where they fit
#   bash scripts/lock.sh --upgrade  # the newest releases that pyproject.toml's ranges allow
#
# After an upgrade: bash scripts/setup.sh, run the tests, and re-measure before comparing
# new results with the committed ones. torch is not in the lock: setup.sh installs the
# pinned CPU build first (an open torch requirement can pull a multi-GB CUDA build), and
# pip's hash check accepts a requirement that an installed package satisfies.
set -euo pipefail
cd "$(dirname "$0")/.."
TOOLS="${TOOLS:-.lock-tools}"
if [ ! -x "$TOOLS/bin/pip-compile" ]; then
  python3 -m venv "$TOOLS"
  "$TOOLS/bin/pip" install --quiet "pip-tools==7.7.0"
fi
CUSTOM_COMPILE_COMMAND="bash scripts/lock.sh" "$TOOLS/bin/pip-compile" --quiet \
  --generate-hashes --strip-extras --no-emit-index-url \
  --extra recipes --extra test --extra bench --extra docs --unsafe-package torch \
  --constraint scripts/lock-constraints.txt \
  --output-file requirements.lock "$@" pyproject.toml
