#!/usr/bin/env bash
# The README's test command: formatting, lints, every Rust test, the
# Python checks of the shipped model files, and the real MAVLink clients. Installs the pinned Python
# packages of tests/py/requirements.txt into a private virtualenv first
# (SWARMGATE_VENV, default /tmp/swarmgate-test-venv), so it runs as is on a
# fresh machine with Rust and Python 3.
set -euo pipefail
cd "$(dirname "$0")/.."
py=$(scripts/py-venv.sh)
cargo fmt --all -- --check
cargo clippy --all-targets -- -D warnings
"$py" tests/py/check_model_files.py
cargo test
# The real-client layer: pymavlink, MAVProxy and MAVSDK against the binary
# cargo test just built.
SWARMGATE_BIN="$PWD/target/debug/swarmgate" "$py" -m pytest -q tests/py
