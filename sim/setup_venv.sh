#!/usr/bin/env bash
# Create (or reuse) the Python venv the simulator and its tests need, and print its python path.
#   WBMPC_VENV    where the venv lives (default $HOME/.cache/wbmpc/venv-py311)
#   WBMPC_PYTHON  interpreter to build it from (default: python3.11 if present, else python3)
# pybullet 3.2.7 ships binary wheels for CPython <= 3.11 on x86_64 only; any newer Python makes pip
# compile Bullet from source for many minutes, so 3.11 is preferred.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="${WBMPC_VENV:-$HOME/.cache/wbmpc/venv-py311}"
REQ="$HERE/requirements.txt"
say() { echo "[setup_venv] $*" >&2; }

if [ -z "${WBMPC_PYTHON:-}" ]; then
    if command -v python3.11 >/dev/null 2>&1; then WBMPC_PYTHON=python3.11
    elif command -v python3 >/dev/null 2>&1; then WBMPC_PYTHON=python3
    else say "no python3 found: install Python 3.11 (e.g. 'apt-get install python3.11 python3.11-venv')"; exit 3
    fi
fi
PY="$VENV/bin/python"
stamp="$VENV/.wbmpc-requirements.sha256"
want="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [ -x "$PY" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    echo "$PY"; exit 0
fi
# one creator at a time (e.g. pytest and cargo test started together on a fresh machine): wait for the
# lock, then check again whether another process finished the venv meanwhile
mkdir -p "$(dirname "$VENV")"
exec 9>"$VENV.lock"
if command -v flock >/dev/null 2>&1; then flock 9; fi
if [ -x "$PY" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    echo "$PY"; exit 0
fi
if [ ! -x "$PY" ]; then
    say "creating venv $VENV with $WBMPC_PYTHON"
    "$WBMPC_PYTHON" -m venv "$VENV" || { say "failed to create a venv: install the venv module (e.g. 'apt-get install python3.11-venv')"; exit 3; }
fi
say "installing $(tr '\n' ' ' < "$REQ")(pybullet is ~100 MB; once)"
"$PY" -m pip install --disable-pip-version-check -q --prefer-binary -r "$REQ" >&2
echo "$want" > "$stamp"
echo "$PY"
