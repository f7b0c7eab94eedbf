#!/usr/bin/env bash
# The test command of README.md (and of CI): set everything up, then run every test suite:
# formatting, lints (clippy -D warnings), the Rust tests (MuJoCo envs included), the Python
# read-back tests and the browser tests of the web demo. The last line printed is the browser tests' "N passed, N failed".
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/setup-e2e.sh

echo "[test] cargo fmt --check"
cargo fmt --all -- --check

features=(--features metarl-cli/mujoco,metarl-envs/mujoco)
# A test run is not an edit loop: incremental caches would only cost time and disk (GBs).
export CARGO_INCREMENTAL=0
mkdir -p target
echo "[test] cargo clippy -D warnings (with and without MuJoCo)"
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo clippy --workspace --all-targets --quiet "${features[@]}" -- -D warnings
echo "[test] rustdoc of the library crates (broken links and private links are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --quiet --features metarl-lab/mujoco,metarl-envs/mujoco,metarl-draw/mujoco \
  -p metarl-core -p metarl-nn -p metarl-envs -p metarl-algos -p metarl-meta -p metarl-records -p metarl-draw \
  -p metarl-lab -p metarl-web
echo "[test] Rust tests"
cargo test --workspace --all-targets "${features[@]}" --no-fail-fast 2>&1 | tee target/cargo-test.log
# Doc examples too (--all-targets skips them).
cargo test --workspace --doc "${features[@]}" 2>&1 | tee -a target/cargo-test.log

export METARL_BIN="$PWD/target/debug/metarl"
echo "[test] Python tests (read-back, the metarl package, Ray)"
# Ray stays on this machine: no auth token, temp files inside tests/python/.ray-tmp (see
# tests/python/conftest.py), a local cluster of 2 CPUs started by the tests.
export RAY_AUTH_MODE=disabled
# A loaded 2-core machine can take longer than Ray's default to start the raylet.
export RAY_raylet_start_wait_time_s=240
.venv/bin/python -m pytest -q tests/python

echo "[test] browser tests"
bash scripts/test-e2e.sh
