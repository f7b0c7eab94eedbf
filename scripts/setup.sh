#!/usr/bin/env bash
# Sets up everything metarl needs on a fresh machine, idempotently:
# - a project-local Python venv (.venv) with the packages the tests read files back with;
# - the pinned MuJoCo wheel, linked into .mujoco/lib for `--features mujoco` builds;
# - the Python package `metarl` (crates/metarl-py + python/metarl) built into .venv with
#   maturin, with Gymnasium, Ray and (for its test) Stable-Baselines3;
# - (later issues add: Chromium for the browser tests, ...).
# Safe to run again: finished steps are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."

log() { printf '[setup] %s\n' "$*"; }

if ! command -v cargo >/dev/null 2>&1; then
    echo "[setup] cargo not found: install Rust (https://rustup.rs) first" >&2
    exit 1
fi

# Python venv for read-back tests (TensorBoard, safetensors) and the Python package later.
if [ ! -x .venv/bin/python ]; then
    log "creating .venv"
    python3 -m venv .venv
fi
stamp=.venv/.metarl-requirements
if [ ! -f "$stamp" ] || ! cmp -s python/requirements-test.txt "$stamp"; then
    log "installing Python test requirements"
    .venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
    .venv/bin/python -m pip install --quiet --disable-pip-version-check -r python/requirements-test.txt
    cp python/requirements-test.txt "$stamp"
fi
# --- MuJoCo (issue 6) -------------------------------------------------------------------
# mujoco-rs 7.0.0 binds exactly MuJoCo 3.17.0. The PyPI wheel ships that library as
# site-packages/mujoco/libmujoco.so.3.17.0 (Debian's libmujoco-dev is 2.2.2, too old), so
# install the pinned wheel into .venv and link it into .mujoco/lib (gitignored), which
# .cargo/config.toml names as MUJOCO_DYNAMIC_LINK_DIR. Relative links: the repo may move.
MUJOCO_VERSION=3.17.0
# (pip's output is captured first: `grep -q` closing the pipe early would fail under pipefail.)
mj_installed=$(.venv/bin/python -m pip show mujoco 2>/dev/null || true)
if ! printf '%s\n' "$mj_installed" | grep -qx "Version: $MUJOCO_VERSION"; then
    log "installing mujoco==$MUJOCO_VERSION into .venv"
    .venv/bin/python -m pip install --quiet --disable-pip-version-check "mujoco==$MUJOCO_VERSION"
fi
mj_lib=$(ls .venv/lib/python*/site-packages/mujoco/libmujoco.so."$MUJOCO_VERSION" 2>/dev/null | head -n 1)
if [ -z "$mj_lib" ]; then
    echo "[setup] the mujoco wheel did not provide libmujoco.so.$MUJOCO_VERSION" >&2
    exit 1
fi
mkdir -p .mujoco/lib
for name in libmujoco.so "libmujoco.so.$MUJOCO_VERSION"; do
    target="../../$mj_lib"
    if [ "$(readlink ".mujoco/lib/$name" 2>/dev/null)" != "$target" ]; then
        log "linking .mujoco/lib/$name -> $mj_lib"
        ln -sfn "$target" ".mujoco/lib/$name"
    fi
done
# --- end MuJoCo -------------------------------------------------------------------------

# --- Python package (issue 10) ----------------------------------------------------------
# Pinned packages first (python/requirements-py.txt: maturin, gymnasium, ray), then SB3 and
# its torch closure with --no-deps (python/requirements-sb3.txt says why), then Meta-World
# 3.1.1 with --no-deps (it pins mujoco 3.3.0; it must share the 3.17.0 above; its scenes are
# what metarl's Meta-World loads), then the extension. The MuJoCo link above must exist
# first: the extension is built with `mujoco`.
for req in requirements-py requirements-sb3 requirements-metaworld; do
    stamp=".venv/.metarl-$req"
    if [ ! -f "$stamp" ] || ! cmp -s "python/$req.txt" "$stamp"; then
        log "installing python/$req.txt"
        nodeps=()
        [ "$req" != requirements-py ] && nodeps=(--no-deps)
        .venv/bin/python -m pip install --quiet --disable-pip-version-check "${nodeps[@]}" -r "python/$req.txt"
        cp "python/$req.txt" "$stamp"
    fi
done
# maturin develop rebuilds only what changed (cargo), then reinstalls the editable package.
log "building the metarl Python package (maturin develop --release)"
VIRTUAL_ENV="$PWD/.venv" .venv/bin/maturin develop --release --quiet --manifest-path crates/metarl-py/Cargo.toml
# --- end Python package -----------------------------------------------------------------

log "done"
