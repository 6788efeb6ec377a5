#!/usr/bin/env bash
# Creates (or reuses) the venv the Python package is built and tested in,
# outside the clone: $HARNESS_VENV, default ~/.cache/harness-venv, with
# python/requirements-dev.txt installed. .ci/run calls it; run it once
# before ./scripts/test.sh on a new machine.
# Not installed here: torch, stable-baselines3 and pufferlib (the PPO
# example's and the adapters' libraries). PyPI's torch wheel for Linux
# pulls the CUDA libraries (several GB) and PyTorch's CPU index is not
# reachable from this project's machines, so the tests that need them skip
# with a notice (python/tests/test_adapters.py); examples/python/
# requirements.txt lists them for a machine that has a CPU torch.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${HARNESS_VENV:-$HOME/.cache/harness-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r python/requirements-dev.txt
echo "python venv: $venv"
