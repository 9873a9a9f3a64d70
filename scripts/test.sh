#!/usr/bin/env bash
# The README's test command: formatting, lints, every Rust test, the
# Python checks of the shipped model files, and the real MAVLink clients. Installs the pinned Python
# packages of tests/py/requirements.txt into a private virtualenv first
# (SWARMGATE_VENV, default /tmp/swarmgate-test-venv), so it runs as is on a
# fresh machine with Rust and Python 3.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${SWARMGATE_VENV:-/tmp/swarmgate-test-venv}
# Reinstall when the pins change (the stamp is the requirements file itself).
if ! cmp -s tests/py/requirements.txt "$venv/.requirements" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r tests/py/requirements.txt
  cp tests/py/requirements.txt "$venv/.requirements"
fi
cargo fmt --all -- --check
cargo clippy --all-targets -- -D warnings
"$venv/bin/python" tests/py/check_model_files.py
cargo test
# The real-client layer: pymavlink, MAVProxy and MAVSDK against the binary
# cargo test just built.
SWARMGATE_BIN="$PWD/target/debug/swarmgate" "$venv/bin/python" -m pytest -q tests/py
