#!/usr/bin/env bash
# The README's test command: formatting, lints, every Rust test, and the
# Python checks of the shipped model files. Installs the pinned Python
# packages of tests/py/requirements.txt into a private virtualenv first
# (SWARMGATE_VENV, default /tmp/swarmgate-test-venv), so it runs as is on a
# fresh machine with Rust and Python 3.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${SWARMGATE_VENV:-/tmp/swarmgate-test-venv}
if ! "$venv/bin/python" -c 'import numpy, safetensors' 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r tests/py/requirements.txt
fi
cargo fmt --all -- --check
cargo clippy --all-targets -- -D warnings
"$venv/bin/python" tests/py/check_model_files.py
cargo test
