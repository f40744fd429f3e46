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

# one profile for tests, benches and the binary: the release build is shared by all three
say "cargo test (workspace, release profile)"
cargo test --workspace --release --locked

say "pytest sim/tests"
if [ -d sim/tests ]; then
    "$PY" -m pytest sim/tests -q
fi

say "benchmarks compile"
cargo bench --workspace --locked --no-run

say "wbmpc check behaviours/*.rhai"
cargo run -q --release --locked -- check behaviours/*.rhai
say "all tests passed"
