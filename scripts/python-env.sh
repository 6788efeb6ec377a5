#!/usr/bin/env bash
# Creates (or reuses) the venv the Python package is built and tested in,
# outside the clone: $HARNESS_VENV, default ~/.cache/harness-venv, with
# python/requirements-dev.txt installed. .ci/run calls it; run it once
# before ./scripts/test.sh on a new machine.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${HARNESS_VENV:-$HOME/.cache/harness-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r python/requirements-dev.txt
echo "python venv: $venv"
