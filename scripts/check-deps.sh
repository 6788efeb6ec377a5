#!/usr/bin/env bash
# The harness is an offline tool: no HTTP client, TLS or cloud object store
# may come back into the normal dependency tree of the `harness` binary or
# of the Python extension (`harness-py`) (issue 30; docs/dependencies.md).
# polars pulls them in through its streaming engine when its own `csv` or
# `parquet` feature is on; the workspace names polars-io's writers instead.
# tokio stays: polars-core needs it.
#
# Reads the resolved tree for this platform (`cargo tree`: no build, and
# no download once the build's crates are in the cargo cache; cargo may
# update Cargo.lock as the build would) and fails, naming the crate and
# the path that brings it, when one is there.
# `cargo tree -i NAME` alone is no test: it exits 0 with "nothing to print"
# when NAME is in Cargo.lock but not in the tree.
set -euo pipefail
cd "$(dirname "$0")/.."

banned=(reqwest hyper h2 tower rustls ring object_store aws-lc-rs native-tls openssl)
status=0
for package in harness harness-py; do
  clean=1
  tree=$(cargo tree -e normal -p "$package" --prefix none -f '{p}')
  for name in "${banned[@]}"; do
    found=$(grep -E "^${name} v" <<<"$tree" | sed 's/ (\*)$//' | sort -u || true)
    if [ -n "$found" ]; then
      status=1
      clean=0
      while read -r spec; do
        echo "check-deps: $package depends on $spec, a network crate (an offline tool needs none):" >&2
        cargo tree -e normal,features -p "$package" -i "${spec%% *}@${spec#* v}" >&2 || true
      done <<<"$found"
    fi
  done
  count=$(cargo tree -e normal,build -p "$package" --prefix none -f '{p}' | sed 's/ (\*)$//' | sort -u | wc -l)
  if [ "$clean" = 1 ]; then
    echo "check-deps: $package: no network crates; $count crates in \`cargo tree -e normal,build\`"
  fi
done
exit "$status"
