#!/usr/bin/env bash
# Run every test of wbmpc on a fresh machine: creates/reuses the Python venv (pinned pybullet), builds the
# Rust workspace, runs the Rust tests, the Python tests under sim/, compiles the benchmarks and checks
# every behaviour in behaviours/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
say() { echo "[test] $*" >&2; }

say "python venv"
PY="$(bash sim/setup_venv.sh)"
export WBMPC_VENV_PYTHON="$PY"

say "cargo test (workspace)"
cargo test --workspace --locked

say "pytest sim/tests"
if [ -d sim/tests ]; then
    "$PY" -m pytest sim/tests -q
fi

say "benchmarks compile"
cargo bench --workspace --locked --no-run -q

if ls behaviours/*.rhai >/dev/null 2>&1 && cargo run -q --release --locked -- --help 2>/dev/null | grep -q '^  check'; then
    say "wbmpc check behaviours/*.rhai"
    for f in behaviours/*.rhai; do cargo run -q --release --locked -- check "$f"; done
fi
say "all tests passed"
