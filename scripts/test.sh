#!/usr/bin/env bash
# The README's test command: the Rust workspace's tests, then the Python
# package (python/, harness-py) built by maturin in the same target
# directory and release profile (only pyo3, numpy and harness-py compile
# again: maturin sets PYO3_BUILD_EXTENSION_MODULE), installed into the venv
# of scripts/python-env.sh (created on first use), and its pytest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
# No network stack in the binary or the extension (docs/dependencies.md).
./scripts/check-deps.sh
cargo test --release --workspace

venv="${HARNESS_VENV:-$HOME/.cache/harness-venv}"
if [ ! -x "$venv/bin/maturin" ] || ! "$venv/bin/python" -c "import gymnasium" 2>/dev/null; then
  ./scripts/python-env.sh
fi
target="${CARGO_TARGET_DIR:-target}"
wheels="$target/wheels"
rm -rf "$wheels"
VIRTUAL_ENV="$venv" "$venv/bin/maturin" build --release --quiet -m python/Cargo.toml -i "$venv/bin/python" -o "$wheels"
"$venv/bin/python" -m pip install -q --disable-pip-version-check --force-reinstall --no-deps "$wheels"/harness-*.whl
"$venv/bin/python" -m pytest -q -rs python/tests
