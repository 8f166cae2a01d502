#!/usr/bin/env bash
# Set up osf-push from nothing, idempotently: .venv with Python 3.11, the pinned dependencies of
# requirements.txt, the wheels' CMake paths repaired, and the colcon workspace built into install/.
# Each stage leaves a stamp (a hash of its inputs) so a second run with nothing changed only checks.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
VENV="$ROOT/.venv"
STAMPS="$VENV/.osf-stamps"

say() { printf '[bootstrap] %s\n' "$*"; }
die() { printf '[bootstrap] ERROR: %s\n' "$*" >&2; exit 1; }
hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }
stamp_ok() { [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }
stamp_set() { mkdir -p "$STAMPS"; printf '%s' "$2" > "$STAMPS/$1"; }

# --- 1. Python 3.11 -----------------------------------------------------------------------------
find_python() {
  local cand pyenv_py=""
  # pyenv's 3.11, wherever its root is, also when no shim is on PATH
  if command -v pyenv >/dev/null 2>&1; then
    pyenv_py=$(PYENV_VERSION=$(pyenv versions --bare 2>/dev/null | grep -E '^3\.11' | tail -n 1) \
      pyenv which python3.11 2>/dev/null || true)
  fi
  for cand in "${PYTHON:-}" python3.11 "$pyenv_py" \
      "${PYENV_ROOT:-${HOME:-/nonexistent}/.pyenv}"/versions/3.11*/bin/python3.11 \
      /usr/local/bin/python3.11 /usr/bin/python3.11; do
    [ -n "$cand" ] || continue
    if command -v "$cand" >/dev/null 2>&1 \
        && "$cand" -c 'import sys, venv; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      command -v "$cand"; return 0
    fi
  done
  return 1
}

if [ ! -x "$VENV/bin/python" ] \
    || ! "$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  PY=$(find_python) || die "no Python 3.11 with venv found. The ROS 2 Jazzy wheels are built for \
CPython 3.11: install it (e.g. 'pyenv install 3.11' or 'apt-get install python3.11-venv') or \
point PYTHON=/path/to/python3.11 at one, then run 'make setup' again."
  say "creating .venv with $PY"
  rm -rf "$VENV"
  "$PY" -m venv "$VENV" || die "'$PY -m venv .venv' failed; is the venv module installed?"
fi

# --- 2. pinned dependencies ----------------------------------------------------------------------
REQ_HASH=$(hash_of requirements.txt)
if ! stamp_ok requirements "$REQ_HASH"; then
  say "installing pinned dependencies from requirements.txt (a few minutes the first time)"
  mkdir -p log
  PIP_LOG="$ROOT/log/pip-install.log"
  # --no-compile: pip byte-compiles one module at a time; stage 2b does it on every core.
  if ! "$VENV/bin/python" -m pip install --disable-pip-version-check --no-compile \
      -r requirements.txt >"$PIP_LOG" 2>&1; then
    if grep -qiE 'connection|timed out|temporary failure|name resolution|unreachable' "$PIP_LOG"; then
      die "the package registry is unreachable (see $PIP_LOG). Check the network or the pip \
index settings (pip config list), then run 'make setup' again."
    fi
    tail -n 15 "$PIP_LOG" >&2
    die "pip could not install requirements.txt; the full log is $PIP_LOG"
  fi
  stamp_set requirements "$REQ_HASH"
fi

# --- 2b. byte-compile the dependencies -----------------------------------------------------------
# Python keeps a compiled module only where it may write it: with PYTHONDONTWRITEBYTECODE set (as
# on the machines this project is built on) every process compiled torch, scipy and the rest
# from source again, and an estimator took 12 s to start (5 s compiled). So compile them once
# here. A few of torch's own test files use Python 3.12 syntax and do not compile; that is all
# compileall's failure status means here, so its log is kept and its status not.
if ! stamp_ok bytecode "$REQ_HASH"; then
  say "byte-compiling the dependencies (about half a minute)"
  mkdir -p log
  "$VENV/bin/python" -m compileall -q -j 0 "$VENV/lib/python3.11/site-packages" \
    >log/compileall.log 2>&1 || true
  stamp_set bytecode "$REQ_HASH"
fi

# --- 3. repair the wheels' CMake paths -----------------------------------------------------------
# The ROS wheels' *Export.cmake files name the Python of the machine that built them; point them
# at this venv's Python headers and numpy headers so rosidl's generated C code compiles here.
PY_INCLUDE=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
NP_INCLUDE=$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')
FIX_KEY="$REQ_HASH:$PY_INCLUDE:$NP_INCLUDE"
if ! stamp_ok cmake-paths "$FIX_KEY"; then
  say "repairing CMake paths in the ROS wheels"
  { grep -rlZ --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" 2>/dev/null || true; } \
    | xargs -0 -r sed -i \
        -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NP_INCLUDE#g" \
        -e "s#/opt/python/cp311-cp311/include/python3.11#$PY_INCLUDE#g"
  if grep -rlq --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" 2>/dev/null; then
    die "some CMake files in .venv/share still name /opt/python/cp311-cp311; a wheel changed its \
layout: look with grep -rl /opt/python .venv/share"
  fi
  stamp_set cmake-paths "$FIX_KEY"
fi

# --- 4. colcon build -----------------------------------------------------------------------------
SRC_HASH=$( { find src calib colcon.meta -type f ! -path '*/__pycache__/*' ! -name '*.pyc' -print0 \
  | sort -z | xargs -0 sha256sum; echo "$REQ_HASH"; } | sha256sum | cut -d' ' -f1)
if ! stamp_ok colcon "$SRC_HASH" || [ ! -f install/setup.sh ]; then
  say "building the colcon workspace (src/ -> install/)"
  mkdir -p log
  # shellcheck disable=SC1091
  source "$VENV/bin/activate"
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  if ! colcon --log-base log build --base-paths src --build-base build --install-base install \
      --metas colcon.meta --event-handlers console_cohesion- summary+ \
      --cmake-args "-DPython3_EXECUTABLE=$VENV/bin/python" >log/colcon-build.log 2>&1; then
    tail -n 25 log/colcon-build.log >&2
    die "colcon build failed. Full output: log/colcon-build.log; per-package logs: log/latest_build/"
  fi
  # Our own modules too, for the same reason as stage 2b (all of them compile).
  "$VENV/bin/python" -m compileall -q -j 0 install >log/compileall-install.log 2>&1 \
    || die "byte-compiling install/ failed: log/compileall-install.log"
  stamp_set colcon "$SRC_HASH"
fi
say "ready: source tools/env.sh to use the workspace"
