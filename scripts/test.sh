#!/usr/bin/env bash
# The README's test command: formatting, lints, every Rust test, the
# Python checks of the shipped model files, the Python package, and the real MAVLink clients. Installs the pinned Python
# packages of tests/py/requirements.txt into a private virtualenv first
# (SWARMGATE_VENV, default /tmp/swarmgate-test-venv), so it runs as is on a
# fresh machine with Rust and Python 3.
set -euo pipefail
cd "$(dirname "$0")/.."
# The virtualenv installs (mostly download and unpacking) while the Rust
# side compiles; its log is shown only if it fails.
venv_log=$(mktemp)
venv_out=$(mktemp)
trap 'rm -f "$venv_log" "$venv_out"' EXIT
scripts/py-venv.sh >"$venv_out" 2>"$venv_log" &
venv_pid=$!
cargo fmt --all -- --check
cargo clippy --workspace --all-targets -- -D warnings
cargo test
wait "$venv_pid" || { cat "$venv_log" >&2; echo "scripts/py-venv.sh failed" >&2; exit 1; }
py=$(cat "$venv_out")
"$py" tests/py/check_model_files.py
# The Python package (python/): `pip install ./python`, built with the
# dev profile here so it reuses what cargo test just compiled (a user's
# plain install builds the release profile).
MATURIN_PEP517_ARGS="--profile dev" "$py" -m pip install --quiet --disable-pip-version-check --no-deps --force-reinstall ./python
# The real-client layer: pymavlink, MAVProxy and MAVSDK against the binary
# cargo test just built. Three at a time: the tests mostly wait on flights
# in real time (one at a time they leave four fifths of a core idle), each
# on its own free ports.
SWARMGATE_BIN="$PWD/target/debug/swarmgate" "$py" -m pytest -q -n 3 --dist worksteal tests/py
